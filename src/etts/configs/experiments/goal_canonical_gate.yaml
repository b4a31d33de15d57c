# Control for the LIBERO-Goal gates: the same six pick-and-place tasks with their own (canonical)
# instructions, init states 40-46, the arms of `oracle_ceiling.yaml`. Where the policy fails here,
# its failures are not about language. The policy is given on the command line:
#   etts run experiments/goal_canonical_gate --set all_arms.policy.checkpoint=DIR/model --arms base
# (docs/experiments/goal-paraphrase-gate.md).
include: ../oracle_ceiling.yaml
name: goal_canonical_gate
env: {suite: libero_goal}
tasks: [libero_goal/1, libero_goal/2, libero_goal/4, libero_goal/6, libero_goal/8, libero_goal/9]
