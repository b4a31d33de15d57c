# Press coloured buttons in order on the tabletop world: the scene never shows how far the sequence got, only the history H_t does (scripted policy, history-aware scripted judges; seconds per arm)
name: tabletop_buttons
env:
  type: tabletop_buttons
  sequence_length: 3
  num_bowls: 4
  max_steps: 80
policy:
  type: tabletop_buttons_scripted
  p_wrong_step: 0.4
verifier:
  type: buttons_oracle
  noise: 0.05
action_verifier:
  type: none
advisor:
  type: buttons_oracle
episodes: 25
baseline: base
# every step verified, so that every executed step enters H_t (strategies/etts_buttons.yaml)
all_arms:
  strategy.interval: 1
  strategy.verify_first_step: true
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: best_of_n, include: [strategies/best_of_n.yaml], set: {strategy.samples: 4}}
  - {name: wo_history, include: [strategies/etts_buttons.yaml], set: {strategy.history: 0}}
  - {name: wo_feedback, include: [strategies/etts_buttons.yaml], set: {strategy.feedback: false}}
  - {name: etts, include: [strategies/etts_buttons.yaml]}
