# Tuning the embedded E-TTS on init states the default never evaluates: the default's 10 tasks on
# bundled init states 40-41 (the default reports 0-1), E-TTS as shipped against η = 0.8 and ε = 0.
# ~12 min on 2 Ray workers. Measured: docs/embedded-default.md ("Measured and dropped").
include: default.yaml
name: default_tune
first_episode: 40
baseline: etts
arms:
  - {name: etts, include: [strategies/etts_embedded.yaml]}
  - {name: etts_eta08, include: [strategies/etts_embedded.yaml], set: {strategy.threshold: 0.8}}
  - {name: etts_eps0, include: [strategies/etts_embedded.yaml], set: {strategy.epsilon: 0.0}}
