# RoboMonkey: N̂=2 samples, Gaussian fit, K̂=10 resampled, action-verifier argmax (the paper's E-CoT setting)
strategy:
  type: robomonkey
  interval: 10
  initial_samples: 2
  resamples: 10
