# Upper bounds: the LIBERO-Object default's E-TTS with oracle modules in place of the trained ones, on the tuning
# init states 40-41 (the LIBERO-Object default reports 0-1). An oracle judges by what the LIBERO scripted expert
# would do from the current state (`type: libero_oracle`, docs/verifiers.md): privileged simulator
# state, so this is a diagnostic of how much each module could still buy, never a deployable
# configuration. ~45 min on 2 Ray workers. Measured: docs/experiments/oracle-ceiling-libero-object.md.
include: ../libero_object_default.yaml
name: object_oracle
first_episode: 40
baseline: etts
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: etts, include: [strategies/etts_embedded.yaml]}
  - name: oracle_verifier
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}}
  - name: oracle_verifier_advisor
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}, advisor: {type: libero_oracle}}
  - name: oracle_action_verifier
    include: [strategies/etts_embedded.yaml]
    set: {action_verifier: {type: libero_oracle}}
  - name: oracle_action_verifier_m1
    include: [strategies/etts_embedded.yaml]
    set: {action_verifier: {type: libero_oracle}, strategy.reasoning_samples: 1}
  - name: oracle_all
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}, advisor: {type: libero_oracle}, action_verifier: {type: libero_oracle}}
