# Ablation: w/o feedback — E-TTS with one knob changed
include: ../strategies/etts.yaml
strategy:
  feedback: false
