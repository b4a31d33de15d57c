# Naive TTS (best-of-N) with N=5, the paper's setting for MolmoAct and Embodied-R1
include: best_of_n.yaml
strategy:
  samples: 5
