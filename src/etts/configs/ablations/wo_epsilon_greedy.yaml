# Ablation: w/o ε-greedy (ε=0) — E-TTS with one knob changed
include: ../strategies/etts.yaml
strategy:
  epsilon: 0.0
