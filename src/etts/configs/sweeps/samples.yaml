# Sample scale vs efficiency: reasoning / action samples M/N (the paper's Table "Ablations on sample scale and efficiency")
include: ../tabletop.yaml
name: sweep_samples
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  - name: etts
    include: [strategies/etts.yaml]
    sweep:
      samples:
        - {strategy.reasoning_samples: 10, strategy.action_samples: 20}
        - {strategy.reasoning_samples: 10, strategy.action_samples: 30}
        - {strategy.reasoning_samples: 10, strategy.action_samples: 50}
        - {strategy.reasoning_samples: 20, strategy.action_samples: 20}
        - {strategy.reasoning_samples: 50, strategy.action_samples: 100}
        - {strategy.reasoning_samples: 100, strategy.action_samples: 100}
