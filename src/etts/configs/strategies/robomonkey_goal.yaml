# RoboMonkey at the LIBERO-Goal E-TTS budget (etts_goal.yaml): N̂ = 4 policy samples at every step,
# Gaussian fit, K̂ = 16 resampled, action-verifier argmax
include: robomonkey_embedded.yaml
strategy:
  interval: 1
