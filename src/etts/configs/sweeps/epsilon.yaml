# Parameter analysis: exploration ε ∈ {0.1, 0.2, 0.3, 0.5, 0.7} (the paper's Table "Ablations on hyperparameter", ε column)
include: ../tabletop.yaml
name: sweep_epsilon
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: etts, include: [strategies/etts.yaml], sweep: {strategy.epsilon: [0.1, 0.2, 0.3, 0.5, 0.7]}}
