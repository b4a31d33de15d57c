# Gate: `goal_plus_grounded_gate`'s plan-factor arm with the action verifier back, asked about the
# canonical instruction of the plan the plan-grounding model finds (`action_verifier: {type:
# plan_grounded}`): the trained action verifier saw canonical instructions only, and under the rewrites
# it picks no better than chance (docs/experiments/goal-paraphrase-gate.md). Models on the command line:
#   etts run experiments/goal_plus_grounded_av_gate --set all_arms.policy.checkpoint=DIR/model \
#       --set all_arms.verifier.model=PG --set all_arms.advisor.model=PG --set all_arms.action_verifier.model=PG \
#       --set all_arms.action_verifier.base.path=AV --runner ray --workers 2
include: goal_plus_grounded_gate.yaml
name: goal_plus_grounded_av_gate
all_arms:
  verifier: {base: {type: none}}
  advisor: {base: {type: none}}
  action_verifier:
    type: plan_grounded
    model: ""
    base: {type: reward_model, path: "", use_reasoning: false}
baseline: etts_pgo_pgav_d1
arms:
  - name: etts_pgo_pgav_d1
    include: [strategies/etts_embedded.yaml]
    set: {policy.feedback_steering: constrain, strategy.epsilon_scope: decision, strategy.interval: 1}
