# Ablation: w/o action scaling (N=1) — E-TTS with one knob changed
include: ../strategies/etts.yaml
strategy:
  action_samples: 1
