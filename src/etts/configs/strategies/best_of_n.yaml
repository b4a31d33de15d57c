# Naive TTS (best-of-N): N=15 independent pairs scored by the reasoning verifier (the paper's E-CoT setting)
strategy:
  type: best_of_n
  interval: 10
  samples: 15
  score: reasoning
