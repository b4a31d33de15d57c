# Parameter analysis: history length K ∈ {0, 1, 3, 5, 10, 20} (the paper's Table "Ablations on hyperparameter", K column) on the button-sequence family, where progress shows only in the history
include: ../tabletop_buttons.yaml
name: sweep_history
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: etts, include: [strategies/etts_buttons.yaml], sweep: {strategy.history: [0, 1, 3, 5, 10, 20]}}
