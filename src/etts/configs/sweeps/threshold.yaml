# Parameter analysis: acceptance threshold η ∈ {0.1, ..., 0.5} (the paper's Table "Ablations on hyperparameter", η column)
include: ../tabletop.yaml
name: sweep_threshold
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: etts, include: [strategies/etts.yaml], sweep: {strategy.threshold: [0.1, 0.2, 0.3, 0.4, 0.5]}}
