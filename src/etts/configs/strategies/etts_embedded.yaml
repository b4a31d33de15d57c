# E-TTS sized for the embedded default on a 2-core CPU: M=4 traces x N=4 actions every Δ=5 steps,
# history K=2 (the paper: M=N=20, Δ=10, K=3 — strategies/etts.yaml). Fewer samples keep the
# default run under 30 minutes; Δ=5 because the small policy's episodes are short (~100-280 steps).
include: etts.yaml
strategy:
  interval: 5
  reasoning_samples: 4
  action_samples: 4
  history: 2
