# Ablation: w/o joint scoring (S_c first, then Ŝ_a) — E-TTS with one knob changed
include: ../strategies/etts.yaml
strategy:
  joint_scoring: false
