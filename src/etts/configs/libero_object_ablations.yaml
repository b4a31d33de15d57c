# The paper's ablation rows on the episodes of the LIBERO-Object negative control
# (libero_object_default.yaml: the 10 tasks, init states 0-1): each arm is its `etts` arm with one
# module switched off (the same rows as libero_object_full, which runs them on 50 init states). ~20 min on 2 Ray workers.
include: libero_object_default.yaml
name: libero_object_ablations
baseline: etts
arms:
  - {name: etts, include: [strategies/etts_embedded.yaml]}
  - {name: wo_feedback, include: [strategies/etts_embedded.yaml], set: {strategy.feedback: false}}
  - {name: wo_reasoning_scaling, include: [strategies/etts_embedded.yaml], set: {strategy.reasoning_samples: 1}}
  - {name: wo_action_scaling, include: [strategies/etts_embedded.yaml], set: {strategy.action_samples: 1}}
  - {name: wo_joint_scoring, include: [strategies/etts_embedded.yaml], set: {strategy.joint_scoring: false}}
  - {name: wo_history, include: [strategies/etts_embedded.yaml], set: {strategy.history: 0}}
  - {name: wo_epsilon_greedy, include: [strategies/etts_embedded.yaml], set: {strategy.epsilon: 0.0}}
