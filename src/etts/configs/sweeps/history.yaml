# Parameter analysis: history length K ∈ {1, 3, 5, 10, 20} (the paper's Table "Ablations on hyperparameter", K column)
include: ../tabletop.yaml
name: sweep_history
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: etts, include: [strategies/etts.yaml], sweep: {strategy.history: [1, 3, 5, 10, 20]}}
