# Hotter reasoning: the base policy and E-TTS (Δ = 1) with the reasoning heads at temperature 2 and 3.
# Verification converts diversity into success only where the samples differ in what matters. The
# shipped policy at temperature 1 rarely samples a wrong plan, so there is little for a verifier to
# reject. Here its reasoning heads sample hotter (reasoning_temperature 2 and 3; actions stay at 1):
# the base policy then meets wrong objects, subtasks and moves in its own traces, and E-TTS verifies
# every step (Δ = 1, so no unverified hot trace acts in between). All ten tasks, init states 40-41,
# which the LIBERO-Object default never evaluates. Measured: docs/experiments/reasoning-temperature.md.
include: ../libero_object_default.yaml
name: object_tune_temperature
first_episode: 40
baseline: base_t2
arms:
  - {name: base_t2, include: [strategies/base.yaml], set: {policy.reasoning_temperature: 2.0}}
  - {name: etts_t2, include: [strategies/etts_embedded.yaml], set: {policy.reasoning_temperature: 2.0, strategy.interval: 1}}
  - {name: base_t3, include: [strategies/base.yaml], set: {policy.reasoning_temperature: 3.0}}
  - {name: etts_t3, include: [strategies/etts_embedded.yaml], set: {policy.reasoning_temperature: 3.0, strategy.interval: 1}}
  # an upper bound for the reasoning verifier alone (privileged state; never deployable)
  - name: oracle_verifier_t3
    include: [strategies/etts_embedded.yaml]
    set: {policy.reasoning_temperature: 3.0, strategy.interval: 1, verifier: {type: libero_oracle}}
