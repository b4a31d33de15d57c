# Gate: can selection among the policy's own samples lift a LIBERO-Goal policy under LIBERO-PRO's
# instruction paraphrases (`libero_goal_lan`)? The oracle ceiling (`oracle_ceiling.yaml`) on the
# six pick-and-place tasks of LIBERO-Goal, for a policy trained on LIBERO-Goal demos with the
# canonical instructions only, given on the command line:
#   etts run experiments/goal_lan_gate --set all_arms.policy.checkpoint=DIR/model --runner ray --workers 2
# (docs/experiments/goal-paraphrase-gate.md).
include: ../oracle_ceiling.yaml
name: goal_lan_gate
env: {suite: libero_goal_lan}
tasks: [libero_goal_lan/1, libero_goal_lan/2, libero_goal_lan/4, libero_goal_lan/6, libero_goal_lan/8, libero_goal_lan/9]
