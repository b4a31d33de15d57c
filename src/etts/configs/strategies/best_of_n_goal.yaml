# Naive best-of-N at the LIBERO-Goal E-TTS budget (etts_goal.yaml): N = 4 independent pairs at every
# step, scored by the reasoning verifier
include: best_of_n_embedded.yaml
strategy:
  interval: 1
  samples: 4
