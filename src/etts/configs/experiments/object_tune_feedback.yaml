# Feedback steering: E-TTS whose next batch must follow the critique (`feedback_steering: constrain`).
# Does feedback steer the embedded policy? Its feedback encoder is a bag of words trained on demo
# states; in closed loop the policy often keeps sampling the subtask a critique rejects. With
# `policy.feedback_steering: constrain` the subtask and move a critique asks for are fixed in the
# next batch's traces (the rest sampled conditioned on them). On the LIBERO-Object default's three hardest tasks
# and init states 40-49 (as object_tune_between), with the shipped advisor and with the oracle one
# (privileged state: an upper bound, never deployable). Measured: docs/experiments/feedback-steering.md.
include: ../libero_object_default.yaml
name: object_tune_feedback
first_episode: 40
episodes: 10
tasks: [libero_object/2, libero_object/4, libero_object/5]
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: etts, include: [strategies/etts_embedded.yaml]}
  - {name: etts_constrain, include: [strategies/etts_embedded.yaml], set: {policy.feedback_steering: constrain}}
  - name: oracle_all
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}, advisor: {type: libero_oracle}, action_verifier: {type: libero_oracle}}
  - name: oracle_all_constrain
    include: [strategies/etts_embedded.yaml]
    set: {verifier: {type: libero_oracle}, advisor: {type: libero_oracle}, action_verifier: {type: libero_oracle},
          policy.feedback_steering: constrain}
