# The method-fidelity knobs on the tabletop world: when ε is drawn (Algorithm 1's per batch vs once per
# decision), how Ŝ_a is normalised, and RoboMonkey's one trace per decision vs independent traces
include: tabletop.yaml
name: tabletop_fidelity
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: etts_eps, include: [strategies/etts.yaml], sweep: {strategy.epsilon_scope: [batch, decision]}}
  - {name: etts_norm, include: [strategies/etts.yaml], sweep: {strategy.normalizer: [sigmoid, minmax, rank]}}
  - {name: robomonkey, include: [strategies/robomonkey.yaml], sweep: {strategy.reasoning: [shared, independent]}}
