# Reasoning vs action scaling under a fixed budget of 60 samples (M + N = 60, ratios 1:5, 1:2, 1:1, 2:1, 5:1; the paper's Q4 figure)
include: ../tabletop.yaml
name: sweep_ratio
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  - name: etts
    include: [strategies/etts.yaml]
    sweep:
      ratio:
        - {strategy.reasoning_samples: 10, strategy.action_samples: 50}
        - {strategy.reasoning_samples: 20, strategy.action_samples: 40}
        - {strategy.reasoning_samples: 30, strategy.action_samples: 30}
        - {strategy.reasoning_samples: 40, strategy.action_samples: 20}
        - {strategy.reasoning_samples: 50, strategy.action_samples: 10}
