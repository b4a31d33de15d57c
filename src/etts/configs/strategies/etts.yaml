# E-TTS with the paper's defaults (appendix "Implementation": Δ=10, ε=0.1, η=0.4, N=20, M=20, K=3, seed 42)
seed: 42
strategy:
  type: etts
  interval: 10
  epsilon: 0.1
  threshold: 0.4
  action_samples: 20
  reasoning_samples: 20
  history: 3
  normalizer: sigmoid   # the paper does not specify Ŝ_a's normalisation: our choice (calibrated: see docs/architecture.md)
  epsilon_scope: batch  # Algorithm 1: u ~ U(0, 1) drawn at every batch (Section 3.3.3 reads once per decision)
  feedback: true
  joint_scoring: true
