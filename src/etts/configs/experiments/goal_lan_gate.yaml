# Gate: can selection among the policy's own samples lift a LIBERO-Goal policy under LIBERO-PRO's
# instruction paraphrases (`libero_goal_lan`)? Every verifier and the advisor are `libero_oracle`
# (privileged: the scripted expert's subtask, move and action at the current state), so this
# measures the ceiling of E-TTS for the policy before any verifier is trained. The policy is given
# on the command line (`--set all_arms.policy.checkpoint=DIR/model`, a folder written by
# `etts train policy` on LIBERO-Goal demos; docs/experiments/goal-paraphrase-gate.md).
# Tasks: the six pick-and-place tasks of LIBERO-Goal (the oracle takes over mid-task only there);
# init states 40-46, which no evaluation uses.
include: ../libero_object.yaml
name: goal_lan_gate
env: {suite: libero_goal_lan}
tasks: [libero_goal_lan/1, libero_goal_lan/2, libero_goal_lan/4, libero_goal_lan/6, libero_goal_lan/8, libero_goal_lan/9]
first_episode: 40
episodes: 7
baseline: base
all_arms:
  verifier: {type: none}
  advisor: {type: none}
  action_verifier: {type: none}
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: base_greedy, include: [strategies/base.yaml], set: {policy.reasoning_temperature: 0.0, policy.action_temperature: 0.0}}
  - name: oracle_all
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}, advisor: {type: libero_oracle}, action_verifier: {type: libero_oracle}}
  - name: oracle_all_d1
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}, advisor: {type: libero_oracle}, action_verifier: {type: libero_oracle}, strategy.interval: 1}
  - name: oracle_verifier
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}, strategy.action_samples: 1, strategy.feedback: false}
  - name: oracle_verifier_d1
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}, strategy.action_samples: 1, strategy.feedback: false, strategy.interval: 1}
  - name: oracle_action_verifier
    include: [strategies/etts_embedded.yaml]
    set: {action_verifier: {type: libero_oracle}, strategy.reasoning_samples: 1, strategy.feedback: false}
  - name: oracle_action_verifier_d1
    include: [strategies/etts_embedded.yaml]
    set: {action_verifier: {type: libero_oracle}, strategy.reasoning_samples: 1, strategy.feedback: false, strategy.interval: 1}
