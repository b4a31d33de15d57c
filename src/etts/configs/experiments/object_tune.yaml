# Tuning the embedded E-TTS on init states the LIBERO-Object default never evaluates: the LIBERO-Object default's 10 tasks on
# bundled init states 40-41 (the LIBERO-Object default reports 0-1), E-TTS as shipped (η = 0.4) against η = 0.2
# and η = 0.6. ~12 min on 2 Ray workers. Measured: docs/experiments/threshold.md.
include: ../libero_object_default.yaml
name: object_tune
first_episode: 40
baseline: etts
arms:
  - {name: etts, include: [strategies/etts_embedded.yaml]}
  - {name: etts_eta06, include: [strategies/etts_embedded.yaml], set: {strategy.threshold: 0.6}}
  - {name: etts_eta02, include: [strategies/etts_embedded.yaml], set: {strategy.threshold: 0.2}}
