# Gate: do trained modules keep what the oracles showed? `goal_plus_steer_gate`'s 60 LIBERO-Plus
# rewrites (the `tune` split) and policy, with E-TTS at Δ = 1 whose reasoning verifier and advisor
# were trained on LIBERO-Plus rewrites (`tune` and `train` splits) that the policy never saw, and
# whose action verifier was trained on the policy's own samples; the advisor states the plan, the
# policy follows it (`feedback_steering: constrain`), ε is drawn per decision. The models are given
# on the command line (docs/experiments/goal-paraphrase-gate.md):
#   etts run experiments/goal_plus_trained_gate --set all_arms.policy.checkpoint=DIR/model \
#       --set all_arms.verifier.backend.model=RV/model --set all_arms.advisor.backend.model=ADV/model \
#       --set all_arms.action_verifier.path=AV --runner ray --workers 2
include: goal_plus_gate.yaml
name: goal_plus_trained_gate
all_arms:
  verifier:
    type: vlm
    backend: {type: transformers, model: ""}
    prompt: textual
    history_images: false
    visual_prompt: true
    camera: agentview
  advisor:
    type: vlm
    backend: {type: transformers, model: ""}
    max_new_tokens: 128  # a critique that states the plan runs to about 100 tokens
    temperature: 0.0
    visual_prompt: true
    history: false
  action_verifier: {type: reward_model, path: "", use_reasoning: false}
arms:
  - {name: base, include: [strategies/base.yaml]}
  - name: etts_d1
    include: [strategies/etts_embedded.yaml]
    set: {policy.feedback_steering: constrain, strategy.epsilon_scope: decision, strategy.interval: 1}
  - name: etts_va_d1
    include: [strategies/etts_embedded.yaml]
    set: {action_verifier: {type: none}, strategy.action_samples: 1, policy.feedback_steering: constrain,
          strategy.epsilon_scope: decision, strategy.interval: 1}
  - name: etts_d1_encode
    include: [strategies/etts_embedded.yaml]
    set: {policy.feedback_steering: encode, strategy.epsilon_scope: decision, strategy.interval: 1}
