# The main job (`etts run`): E-TTS against the base policy, the knowledge-matched baseline, best-of-N and
# RoboMonkey on held-out LIBERO-Plus rewrites of LIBERO-Goal's instructions (components/libero_goal_plus.yaml),
# which the policy cannot read and a zero-shot plan judge can (all-MiniLM-L6-v2 by nearest canonical
# instruction or plan sentence, nothing learned from any rewrite; a scene model judges the rest of the trace).
# Arms: the in-house reasoning VLA alone (sampled and greedy); the same policy reading the judge's reading
# of the instruction (`_grounded_zero_shot`: the knowledge-matched baseline, no extra samples); and over
# that grounded policy, naive best-of-N, RoboMonkey and E-TTS at the same sample budget. Episodes: the first
# five `eval` rewrites of each of the eight trained tasks (39 episodes, init state 0), which no model was
# trained or tuned on. Each arm is the arm of the same name in `libero_goal_plus_full`, the larger preset
# (119 rewrites, the trained judge's variants and every ablation row); `etts run libero_object_default` is
# the negative control on LIBERO-Object.
include: components/libero_goal_plus.yaml
name: default
baseline: base_grounded_zero_shot
tasks:
  - libero_goal/1109
  - libero_goal/1111
  - libero_goal/1113
  - libero_goal/1115
  - libero_goal/1117
  - libero_goal/1155
  - libero_goal/1157
  - libero_goal/1159
  - libero_goal/1161
  - libero_goal/1174
  - libero_goal/1176
  - libero_goal/1178
  - libero_goal/1180
  - libero_goal/1182
  - libero_goal/1263
  - libero_goal/1265
  - libero_goal/1267
  - libero_goal/1269
  - libero_goal/1271
  - libero_goal/1346
  - libero_goal/1348
  - libero_goal/1350
  - libero_goal/1352
  - libero_goal/1354
  - libero_goal/1394
  - libero_goal/1396
  - libero_goal/1398
  - libero_goal/1400
  - libero_goal/1402
  - libero_goal/1434
  - libero_goal/1436
  - libero_goal/1438
  - libero_goal/1440
  - libero_goal/1442
  - libero_goal/1469
  - libero_goal/1471
  - libero_goal/1473
  - libero_goal/1475
  - libero_goal/1477
arms:
  - {name: base, include: [strategies/base.yaml]}
  # the same policy decoded greedily (temperature 0), as VLAs are usually run without TTS
  - {name: base_greedy, include: [strategies/base.yaml], set: {policy.reasoning_temperature: 0.0, policy.action_temperature: 0.0}}
  # the policy reading the zero-shot judge's reading of the instruction (policies/goal_grounded_zero_shot.yaml)
  - {name: base_grounded_zero_shot, include: [strategies/base.yaml, policies/goal_grounded_zero_shot.yaml]}
  - {name: best_of_n_grounded_zero_shot, include: [strategies/best_of_n_goal.yaml, policies/goal_grounded_zero_shot.yaml]}
  - {name: robomonkey_grounded_zero_shot, include: [strategies/robomonkey_goal.yaml, policies/goal_grounded_zero_shot.yaml]}
  - {name: etts_grounded_zero_shot, include: [strategies/etts_goal.yaml, policies/goal_grounded_zero_shot.yaml], set: {action_verifier: {type: none}}}
