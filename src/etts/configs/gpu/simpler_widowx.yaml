# SimplerEnv's WidowX (Bridge) visual-matching evaluation, the paper's main benchmark: its four tasks,
# object configurations 0-23 of each (24 episodes per task, as SimplerEnv's own Bridge scripts), the
# tasks' own step limits (60; 120 for the eggplant) and SimplerEnv's success (at the last step), with
# E-CoT's Bridge checkpoint, the Qwen2.5-VL-7B verifier and advisor, and E-TTS at the paper's budget
# against the base policy, naive best-of-N and RoboMonkey. A GPU machine: `etts setup simpler`, then
# `etts run gpu/simpler_widowx`. Every stand-in for an asset the install lacks is recorded with each
# episode (docs/simplerenv.md).
name: simpler_widowx
env:
  type: simpler
  image_size: 224  # OpenVLA / E-CoT's input size
policy:
  type: ecot
  checkpoint: Embodied-CoT/ecot-openvla-7b-bridge
  unnorm_key: bridge_orig  # Bridge statistics; its gripper dim decodes to [0, 1] (1 = open)
verifier:
  type: vlm
  backend: {type: transformers, model: Qwen/Qwen2.5-VL-7B-Instruct}
  prompt: textual
  camera: 3rd_view_camera
advisor:
  type: vlm
  backend: {type: transformers, model: Qwen/Qwen2.5-VL-7B-Instruct}
action_verifier:
  # No Bridge action verifier is shipped: train one with `etts train action-verifier` and point here.
  type: reward_model
  path: runs/action_verifier_bridge
tasks: []  # all four
episodes: 24
include: ../strategies/etts.yaml
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: best_of_n, include: [strategies/best_of_n.yaml]}
  - {name: robomonkey, include: [strategies/robomonkey.yaml]}
  - {name: etts, include: [strategies/etts.yaml]}
