# The grounded LIBERO-Goal policy (policies/goal_grounded.yaml) reading the zero-shot plan judge's reading of the instruction, with the judges zero-shot too
include: [goal_grounded.yaml, goal_zero_shot.yaml]
policy:
  model: etts:weights/libero_goal/plan_zero_shot
