# The negative control on LIBERO-Object (`etts run libero_object_default`): the in-house reasoning
# VLA alone (sampled and greedy), naive best-of-N, RoboMonkey and E-TTS, on bundled evaluation init
# states that no model was trained on. Every LIBERO-Object task is one pick-and-place that the
# instruction's object word fixes, and the policy's failures are grasps no sample gets right: the
# oracle ceiling says selection cannot help here, and it does not (docs/libero-object-control.md).
# Under 30 minutes on a 2-core CPU; `etts run libero_object_full` is the larger preset (50 init
# states, every ablation row).
include: components/libero_object.yaml
name: libero_object_default
episodes: 2
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  # the same policy decoded greedily (temperature 0), as VLAs are usually run without TTS
  - {name: base_greedy, include: [strategies/base.yaml], set: {policy.reasoning_temperature: 0.0, policy.action_temperature: 0.0}}
  - {name: best_of_n, include: [strategies/best_of_n_embedded.yaml]}
  - {name: robomonkey, include: [strategies/robomonkey_embedded.yaml]}
  - {name: etts, include: [strategies/etts_embedded.yaml]}
