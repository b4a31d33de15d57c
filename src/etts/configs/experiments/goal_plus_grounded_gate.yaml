# Gate: trained modules whose plan judgment comes from a plan-grounding model. `goal_plus_trained_gate`'s
# 60 LIBERO-Plus rewrites (the `tune` split), policy and trained modules, with the reasoning verifier
# and the advisor wrapped (`type: plan_grounded`): the verifier's P(yes) is multiplied by
# P(the trace's plan | instruction), and the advisor's critique states the most likely plan when the
# rejected trace plans another. The plan-grounding model is trained on paraphrases the policy never
# saw; for this gate on the `train` split alone, so that the 60 `tune` rewrites are held out from it
# too. The `_plan` arms' advisor states the plan alone (`base: {type: none}`): no subtask or move for
# the policy to be held to, where the trained advisor's are less often right than the policy's own.
# Models on the command line (docs/experiments/goal-paraphrase-gate.md):
#   etts run experiments/goal_plus_grounded_gate --set all_arms.policy.checkpoint=DIR/model \
#       --set all_arms.verifier.model=PG --set all_arms.advisor.model=PG \
#       --set all_arms.verifier.base.backend.model=RV/model --set all_arms.advisor.base.backend.model=ADV/model \
#       --set all_arms.action_verifier.path=AV --runner ray --workers 2
include: goal_plus_gate.yaml
name: goal_plus_grounded_gate
all_arms:
  verifier:
    type: plan_grounded
    model: ""
    base:
      type: vlm
      backend: {type: transformers, model: ""}
      prompt: textual
      history_images: false
      visual_prompt: true
      camera: agentview
  advisor:
    type: plan_grounded
    model: ""
    min_confidence: 0.5
    base:
      type: vlm
      backend: {type: transformers, model: ""}
      max_new_tokens: 128
      temperature: 0.0
      visual_prompt: true
      history: false
  action_verifier: {type: reward_model, path: "", use_reasoning: false}
arms:
  - {name: base, include: [strategies/base.yaml]}
  - name: etts_pg_d1
    include: [strategies/etts_embedded.yaml]
    set: {policy.feedback_steering: constrain, strategy.epsilon_scope: decision, strategy.interval: 1}
  - name: etts_pg_va_d1
    include: [strategies/etts_embedded.yaml]
    set: {action_verifier: {type: none}, strategy.action_samples: 1, policy.feedback_steering: constrain,
          strategy.epsilon_scope: decision, strategy.interval: 1}
  - name: etts_pg_plan_d1
    include: [strategies/etts_embedded.yaml]
    set: {advisor.base: {type: none}, policy.feedback_steering: constrain, strategy.epsilon_scope: decision, strategy.interval: 1}
  - name: etts_pg_plan_va_d1
    include: [strategies/etts_embedded.yaml]
    set: {advisor.base: {type: none}, action_verifier: {type: none}, strategy.action_samples: 1, policy.feedback_steering: constrain,
          strategy.epsilon_scope: decision, strategy.interval: 1}
  # the reasoning verifier is the plan factor alone (no trained VLM judge), the advisor states the plan alone
  - name: etts_pgo_va_d1
    include: [strategies/etts_embedded.yaml]
    set: {verifier.base: {type: none}, advisor.base: {type: none}, action_verifier: {type: none}, strategy.action_samples: 1,
          policy.feedback_steering: constrain, strategy.epsilon_scope: decision, strategy.interval: 1}
  - name: etts_pgo_va_d1_e0
    include: [strategies/etts_embedded.yaml]
    set: {verifier.base: {type: none}, advisor.base: {type: none}, action_verifier: {type: none}, strategy.action_samples: 1,
          policy.feedback_steering: constrain, strategy.epsilon: 0.0, strategy.interval: 1}
  # the plan factor times the scene's judgement of the rest of the trace (`scene_consistency`: a
  # plan-scoped reasoning VLA trained on the demonstrations judges subtask, move, points and boxes)
  - name: etts_pgsc_va_d1
    include: [strategies/etts_embedded.yaml]
    set: {verifier.base: {type: scene_consistency, model: "etts:weights/libero_goal/consistency"}, advisor.base: {type: none},
          action_verifier: {type: none}, strategy.action_samples: 1, policy.feedback_steering: constrain,
          strategy.epsilon_scope: decision, strategy.interval: 1}
