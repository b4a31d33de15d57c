# E-TTS as the button-sequence preset runs it (tabletop_buttons.yaml): every step verified (Δ = 1,
# step 0 included), so that every executed step enters the history; up to M = 4 reasoning traces
# per decision with one action each; the paper's ε, η and K = 3.
include: etts.yaml
strategy:
  interval: 1
  verify_first_step: true
  reasoning_samples: 4
  action_samples: 1
