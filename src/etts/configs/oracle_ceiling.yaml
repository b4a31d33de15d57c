# The oracle ceiling of a policy on LIBERO, measured before any verifier is trained: the policy
# alone (sampled and greedy) against E-TTS whose modules are `libero_oracle` (privileged: the
# scripted expert's subtask, move and action at the current state), all three or one at a time,
# at Δ = 5 and at Δ = 1. If even these arms do not beat the stronger base by a margin worth having,
# failures are not choices among the policy's samples and no trained verifier will fix them.
# Point it at your policy and tasks, e.g.
#   etts run oracle_ceiling --set all_arms.policy.checkpoint=DIR/model --set env.suite=libero_goal \
#       --set 'tasks=[libero_goal/1,libero_goal/8]' --runner ray --workers 2
# The oracles take over mid-task for one pick-and-place (LIBERO-Object, -Spatial and the
# pick-and-place tasks of LIBERO-Goal); init states 40-46, which the bundled evaluations never use.
include: components/libero_object.yaml
name: oracle_ceiling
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
