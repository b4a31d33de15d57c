# E-TTS for MolmoAct as in the paper: the E-CoT settings with at most M=25 reasoning batches
include: etts.yaml
strategy:
  reasoning_samples: 25
