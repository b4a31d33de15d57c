# E-TTS for Embodied-R1 as in the paper: M=20 reasoning batches and a lower threshold η=0.3
include: etts.yaml
strategy:
  reasoning_samples: 20
  threshold: 0.3
