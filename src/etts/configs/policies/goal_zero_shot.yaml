# The zero-shot plan judge (all-MiniLM-L6-v2, nothing learned from any rewrite) wherever the LIBERO-Goal setting reads a plan judge: the verifier's plan factor and the advisor
# Merged after a strategy preset; with `policies/goal_grounded_zero_shot.yaml` the grounded policy
# reads it too.
verifier:
  type: plan_grounded
  model: etts:weights/libero_goal/plan_zero_shot
advisor:
  type: plan_grounded
  model: etts:weights/libero_goal/plan_zero_shot
