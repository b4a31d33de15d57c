# Ablation: w/o reasoning scaling (M=1) — E-TTS with one knob changed
include: ../strategies/etts.yaml
strategy:
  reasoning_samples: 1
