# Ablation: w/o history buffer (K=0) — E-TTS with one knob changed
include: ../strategies/etts.yaml
strategy:
  history: 0
