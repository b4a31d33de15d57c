# RoboMonkey at the embedded E-TTS budget: N̂=4 samples, Gaussian fit, K̂=16 resampled every Δ=5
# steps, action-verifier argmax (the paper's setting, N̂=2, K̂=10 every 10 steps: robomonkey.yaml)
strategy:
  type: robomonkey
  interval: 5
  initial_samples: 4
  resamples: 16
