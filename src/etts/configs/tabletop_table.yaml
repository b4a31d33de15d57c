# Every strategy and every ablation row of the paper's table on the tabletop env (seconds; tests and tutorials)
include: tabletop.yaml
name: tabletop_table
episodes: 5
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: best_of_n, include: [strategies/best_of_n.yaml]}
  - {name: robomonkey, include: [strategies/robomonkey.yaml]}
  - {name: wo_feedback, include: [ablations/wo_feedback.yaml]}
  - {name: wo_reasoning_scaling, include: [ablations/wo_reasoning_scaling.yaml]}
  - {name: wo_action_scaling, include: [ablations/wo_action_scaling.yaml]}
  - {name: wo_joint_scoring, include: [ablations/wo_joint_scoring.yaml]}
  - {name: wo_history, include: [ablations/wo_history.yaml]}
  - {name: wo_epsilon_greedy, include: [ablations/wo_epsilon_greedy.yaml]}
  - {name: etts, include: [strategies/etts.yaml]}
