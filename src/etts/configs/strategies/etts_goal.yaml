# E-TTS as the LIBERO-Goal setting runs it (components/libero_goal_plus.yaml): every step verified (Δ = 1),
# up to M = 4 reasoning traces per decision with one action each (N = 1: the action verifier is at
# chance under rewritten instructions, docs/experiments/goal-paraphrase-gate.md), ε drawn once per
# decision; η, K and the min-max Ŝ_a of the embedded budget (etts_embedded.yaml).
include: etts_embedded.yaml
strategy:
  interval: 1
  action_samples: 1
  epsilon_scope: decision
