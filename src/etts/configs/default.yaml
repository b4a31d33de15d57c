# The main job (`etts run`): the embedded default on LIBERO-Object — the in-house reasoning VLA
# alone (base), naive best-of-N, RoboMonkey and E-TTS, on bundled evaluation init states that no
# model was trained on. Sized to finish in under 30 minutes on a 2-core CPU (docs/embedded-default.md);
# `etts run libero_object_full` is the larger preset (50 init states, every ablation row).
include: libero_object.yaml
name: default
episodes: 2
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  # the same policy decoded greedily (temperature 0), as VLAs are usually run without TTS
  - {name: base_greedy, include: [strategies/base.yaml], set: {policy.reasoning_temperature: 0.0, policy.action_temperature: 0.0}}
  - {name: best_of_n, include: [strategies/best_of_n_embedded.yaml]}
  - {name: robomonkey, include: [strategies/robomonkey_embedded.yaml]}
  - {name: etts, include: [strategies/etts_embedded.yaml]}
