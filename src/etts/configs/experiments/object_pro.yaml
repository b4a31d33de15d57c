# A harder evaluation: the LIBERO-Object default's models on LIBERO-PRO's object perturbation of LIBERO-Object
# (`libero_object_object`: each task's target object or the basket is a recoloured or resized copy;
# the instruction is unchanged), bundled init states 0-1 as in the LIBERO-Object default. `oracle_all` is E-TTS
# with all three modules replaced by `libero_oracle` (privileged state: an upper bound of what
# verification can buy here, never a deployable setting). ~15 min on 2 Ray workers.
# Measured: docs/experiments/libero-pro-perturbations.md.
include: ../libero_object_default.yaml
name: object_pro
env: {suite: libero_object_object}
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: etts, include: [strategies/etts_embedded.yaml]}
  - name: oracle_all
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}, advisor: {type: libero_oracle}, action_verifier: {type: libero_oracle}}
