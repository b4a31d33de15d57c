# What acts between the embedded E-TTS's decisions, tuned on the LIBERO-Object default's three
# hardest tasks (2, 4, 5) and on init states 40-49, which the LIBERO-Object default never evaluates.
# 12 min on 2 Ray workers. Measured: docs/experiments/between-decisions.md.
#   etts_reuse: `between: reuse_reasoning` keeps the executed (verified) reasoning on the Δ - 1 steps
#     after a decision and samples only the action, as E-CoT reuses its reasoning; the shipped
#     `between: base` draws a fresh base-policy sample there, so the verifiers choose one step in Δ.
include: ../libero_object_default.yaml
name: object_tune_between
first_episode: 40
episodes: 10
tasks: [libero_object/2, libero_object/4, libero_object/5]
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: etts, include: [strategies/etts_embedded.yaml]}
  - {name: etts_reuse, include: [strategies/etts_embedded.yaml], set: {strategy.between: reuse_reasoning}}
