# Diagnostic (not E-TTS): what the plan-grounding model's language knowledge is worth when handed to
# the policy directly. `goal_plus_gate`'s 60 LIBERO-Plus rewrites and policy; the policy reads, in
# place of each rewrite, the canonical instruction of the plan the plan-grounding model finds in it
# (`policy: {type: instruction_grounded}`), sampled as the base arm samples. Models on the command line:
#   etts run experiments/goal_plus_grounded_instruction --set all_arms.policy.base.checkpoint=DIR/model \
#       --set all_arms.policy.model=PG --runner ray --workers 2
# (docs/experiments/goal-paraphrase-gate.md).
include: goal_plus_gate.yaml
name: goal_plus_grounded_instruction
all_arms:
  policy:
    type: instruction_grounded
    model: ""
    base: {type: embedded_ecot, checkpoint: "", reasoning_temperature: 1.0, action_temperature: 1.0}
baseline: base_grounded
arms:
  - {name: base_grounded, include: [strategies/base.yaml]}
