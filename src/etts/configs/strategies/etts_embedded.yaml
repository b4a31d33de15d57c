# E-TTS sized for the embedded default on a 2-core CPU: M=4 traces x N=4 actions every Δ=5 steps,
# history K=2 (the paper: M=N=20, Δ=10, K=3 — strategies/etts.yaml). Fewer samples keep the
# default run under 30 minutes; Δ=5 because the small policy's episodes are short (~100-280 steps).
#
# Ŝ_a = min-max over each batch's N actions (the paper does not say how it normalises S_a; the
# paper preset's sigmoid is our choice): the embedded action verifier's Bradley-Terry logits sit
# within about ±0.3 of 0, so their sigmoid is ≈ 0.5 and S = S_c · Ŝ_a stays below η = 0.4
# (docs/experiments/budget.md). With min-max the best action of a batch has Ŝ_a = 1, so η becomes a
# threshold on the reasoning verifier's P(yes).
include: etts.yaml
strategy:
  interval: 5
  reasoning_samples: 4
  action_samples: 4
  history: 2
  normalizer: minmax
