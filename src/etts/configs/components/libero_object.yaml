# Components of the LIBERO-Object preset (the negative control): the in-house reasoning VLA and verifiers
# shipped in etts/weights (trained here by `etts train ...`, see docs/libero-object-control.md).
# Evaluation uses LIBERO's bundled init states, which no model was trained on (demos use random resets).
name: libero_object
env:
  type: libero
  suite: libero_object
  image_size: 128
  init: bundled
policy:
  type: embedded_ecot
  checkpoint: etts:weights/policy
  reasoning_temperature: 1.0
  action_temperature: 1.0
verifier:
  type: vlm
  backend: {type: transformers, model: etts:weights/reasoning_verifier}
  prompt: textual
  history_images: false  # trained on prompts without past images; K is strategy.history
  visual_prompt: true
  camera: agentview
advisor:
  type: vlm
  backend: {type: transformers, model: etts:weights/feedback_advisor}
  max_new_tokens: 64
  temperature: 0.0
  visual_prompt: true
  history: false  # trained on feedback prompts without the history block (Algorithm 1 has it: `true`)
action_verifier:
  type: reward_model
  path: etts:weights/action_verifier
  use_reasoning: false  # trained on (image, instruction, action) only
# All 10 tasks (the policy was trained on all of them; the verifiers and the advisor on the demos of
# tasks 0, 1, 2, 4, 5, 7 and 9: docs/libero-object-control.md).
tasks: []
include: strategies/etts_embedded.yaml
