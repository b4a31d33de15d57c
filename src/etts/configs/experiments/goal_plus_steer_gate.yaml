# Gate: can feedback that names the plan win the episodes whose plan the policy never samples?
# `goal_plus_gate`'s 60 LIBERO-Plus rewrites and policy; the oracle arms are E-TTS with all three
# modules as `libero_oracle` (privileged: an upper bound, never deployable), the advisor's critique
# stating the expert's plan when the criticised trace plans another task, and the policy fixing the
# plan, subtask and move a critique states (`feedback_steering: constrain`); ε drawn once per
# decision. At Δ = 1, and at Δ = 5 with the executed trace reused in between; and at Δ = 1 with the
# reasoning verifier and advisor as oracles and no action verifier (one action per trace). The base arms are
# `goal_plus_gate`'s. The policy is given on the command line:
#   etts run experiments/goal_plus_steer_gate --set all_arms.policy.checkpoint=DIR/model --runner ray --workers 2
# (docs/experiments/goal-paraphrase-gate.md).
include: goal_plus_gate.yaml
name: goal_plus_steer_gate
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: base_greedy, include: [strategies/base.yaml], set: {policy.reasoning_temperature: 0.0, policy.action_temperature: 0.0}}
  - name: oracle_steer_d1
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}, advisor: {type: libero_oracle}, action_verifier: {type: libero_oracle},
          policy.feedback_steering: constrain, strategy.epsilon_scope: decision, strategy.interval: 1}
  - name: oracle_steer
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}, advisor: {type: libero_oracle}, action_verifier: {type: libero_oracle},
          policy.feedback_steering: constrain, strategy.epsilon_scope: decision, strategy.between: reuse_reasoning}
  - name: oracle_steer_va_d1
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}, advisor: {type: libero_oracle}, action_verifier: {type: none}, strategy.action_samples: 1,
          policy.feedback_steering: constrain, strategy.epsilon_scope: decision, strategy.interval: 1}
