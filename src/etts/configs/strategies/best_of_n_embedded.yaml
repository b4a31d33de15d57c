# Naive best-of-N at the embedded E-TTS budget: N = M x N = 16 independent pairs every Δ=5 steps,
# scored by the reasoning verifier (the paper's E-CoT setting, N=15 every 10 steps: best_of_n.yaml)
strategy:
  type: best_of_n
  interval: 5
  samples: 16
  score: reasoning
