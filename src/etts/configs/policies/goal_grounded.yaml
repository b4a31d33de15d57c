# The LIBERO-Goal policy reading the plan judge's reading of the instruction before it acts (instruction_grounded): the knowledge-matched baseline's policy
# Every prompt's instruction is replaced by the canonical instruction of the plan the trained plan
# judge finds in it (the same model the verifier's plan factor and the advisor read); feedback,
# sampling and everything else are the shipped policy's. With E-TTS over it, the judge's knowledge
# reaches the policy before the first batch as well as through the verifier and the feedback.
policy:
  type: instruction_grounded
  model: etts:weights/libero_goal/plan_grounding
  base:
    type: embedded_ecot
    checkpoint: etts:weights/libero_goal/policy
    reasoning_temperature: 1.0
    action_temperature: 1.0
    feedback_steering: constrain
