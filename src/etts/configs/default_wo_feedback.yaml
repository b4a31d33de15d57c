# The default's E-TTS arm with feedback off (the wo_feedback ablation row), same episodes:
# isolates what the feedback advisor contributes (docs/embedded-default.md).
include: default.yaml
name: default_wo_feedback
arms:
  - {name: wo_feedback, include: [strategies/etts_embedded.yaml], set: {strategy.feedback: false}}
baseline: null
