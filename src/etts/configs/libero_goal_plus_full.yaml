# The larger preset of the LIBERO-Goal setting (components/libero_goal_plus.yaml): every `eval` rewrite of the
# eight LIBERO-Goal tasks the policy was trained on (0, 1, 2, 4, 6, 7, 8, 9; 119 rewrites, init state 0
# each), every strategy at the same sample budget and every ablation row of E-TTS. About three hours on
# 2 cores with `--runner ray --workers 2`. The task list is `etts.envs.libero.plus_tasks.rewrites(
# "libero_goal", ("eval",), bases)` (a test checks it).
include: components/libero_goal_plus.yaml
name: libero_goal_plus_full
baseline: base
tasks:
  - libero_goal/1109
  - libero_goal/1111
  - libero_goal/1113
  - libero_goal/1115
  - libero_goal/1117
  - libero_goal/1119
  - libero_goal/1121
  - libero_goal/1123
  - libero_goal/1125
  - libero_goal/1127
  - libero_goal/1129
  - libero_goal/1131
  - libero_goal/1133
  - libero_goal/1135
  - libero_goal/1137
  - libero_goal/1139
  - libero_goal/1141
  - libero_goal/1143
  - libero_goal/1155
  - libero_goal/1157
  - libero_goal/1159
  - libero_goal/1161
  - libero_goal/1174
  - libero_goal/1176
  - libero_goal/1178
  - libero_goal/1180
  - libero_goal/1182
  - libero_goal/1184
  - libero_goal/1186
  - libero_goal/1188
  - libero_goal/1190
  - libero_goal/1192
  - libero_goal/1194
  - libero_goal/1196
  - libero_goal/1198
  - libero_goal/1200
  - libero_goal/1263
  - libero_goal/1265
  - libero_goal/1267
  - libero_goal/1269
  - libero_goal/1271
  - libero_goal/1273
  - libero_goal/1275
  - libero_goal/1277
  - libero_goal/1279
  - libero_goal/1281
  - libero_goal/1283
  - libero_goal/1285
  - libero_goal/1287
  - libero_goal/1289
  - libero_goal/1291
  - libero_goal/1293
  - libero_goal/1295
  - libero_goal/1346
  - libero_goal/1348
  - libero_goal/1350
  - libero_goal/1352
  - libero_goal/1354
  - libero_goal/1356
  - libero_goal/1358
  - libero_goal/1360
  - libero_goal/1362
  - libero_goal/1364
  - libero_goal/1366
  - libero_goal/1368
  - libero_goal/1370
  - libero_goal/1372
  - libero_goal/1374
  - libero_goal/1376
  - libero_goal/1378
  - libero_goal/1380
  - libero_goal/1382
  - libero_goal/1394
  - libero_goal/1396
  - libero_goal/1398
  - libero_goal/1400
  - libero_goal/1402
  - libero_goal/1404
  - libero_goal/1406
  - libero_goal/1408
  - libero_goal/1410
  - libero_goal/1412
  - libero_goal/1414
  - libero_goal/1416
  - libero_goal/1418
  - libero_goal/1420
  - libero_goal/1422
  - libero_goal/1434
  - libero_goal/1436
  - libero_goal/1438
  - libero_goal/1440
  - libero_goal/1442
  - libero_goal/1444
  - libero_goal/1446
  - libero_goal/1448
  - libero_goal/1450
  - libero_goal/1452
  - libero_goal/1454
  - libero_goal/1456
  - libero_goal/1469
  - libero_goal/1471
  - libero_goal/1473
  - libero_goal/1475
  - libero_goal/1477
  - libero_goal/1479
  - libero_goal/1481
  - libero_goal/1483
  - libero_goal/1485
  - libero_goal/1487
  - libero_goal/1489
  - libero_goal/1491
  - libero_goal/1493
  - libero_goal/1495
  - libero_goal/1497
  - libero_goal/1499
  - libero_goal/1501
  - libero_goal/1503
  - libero_goal/1505
  - libero_goal/1507
arms:
  - {name: base, include: [strategies/base.yaml]}
  # the same policy decoded greedily (temperature 0), as VLAs are usually run without TTS
  - {name: base_greedy, include: [strategies/base.yaml], set: {policy.reasoning_temperature: 0.0, policy.action_temperature: 0.0}}
  - {name: best_of_n, include: [strategies/best_of_n_goal.yaml]}
  - {name: robomonkey, include: [strategies/robomonkey_goal.yaml]}
  - {name: etts, include: [strategies/etts_goal.yaml], set: {action_verifier: {type: none}}}
  # the knowledge-matched arms: the same policy reading the plan judge's reading of the instruction
  # (policies/goal_grounded.yaml), alone and under each strategy, with the trained judge and with the
  # zero-shot judge (policies/goal_grounded_zero_shot.yaml: grounding, verifier and advisor; the default's arms)
  - {name: base_grounded, include: [strategies/base.yaml, policies/goal_grounded.yaml]}
  - {name: best_of_n_grounded, include: [strategies/best_of_n_goal.yaml, policies/goal_grounded.yaml]}
  - {name: robomonkey_grounded, include: [strategies/robomonkey_goal.yaml, policies/goal_grounded.yaml]}
  - {name: etts_grounded, include: [strategies/etts_goal.yaml, policies/goal_grounded.yaml], set: {action_verifier: {type: none}}}
  - {name: base_grounded_zero_shot, include: [strategies/base.yaml, policies/goal_grounded_zero_shot.yaml]}
  - {name: best_of_n_grounded_zero_shot, include: [strategies/best_of_n_goal.yaml, policies/goal_grounded_zero_shot.yaml]}
  - {name: robomonkey_grounded_zero_shot, include: [strategies/robomonkey_goal.yaml, policies/goal_grounded_zero_shot.yaml]}
  - {name: etts_grounded_zero_shot, include: [strategies/etts_goal.yaml, policies/goal_grounded_zero_shot.yaml], set: {action_verifier: {type: none}}}
  # ablations: each is `etts` with one knob changed (ablations/<row>.yaml where the row is the paper's)
  - {name: wo_feedback, include: [strategies/etts_goal.yaml], set: {action_verifier: {type: none}, strategy.feedback: false}}
  - {name: wo_reasoning_scaling, include: [strategies/etts_goal.yaml], set: {action_verifier: {type: none}, strategy.reasoning_samples: 1}}
  - {name: wo_epsilon_greedy, include: [strategies/etts_goal.yaml], set: {action_verifier: {type: none}, strategy.epsilon: 0.0}}
  - {name: wo_history, include: [strategies/etts_goal.yaml], set: {action_verifier: {type: none}, strategy.history: 0}}
  # `etts` samples one action per trace; these rows scale actions too (N = 4, the action verifier on)
  - {name: with_action_scaling, include: [strategies/etts_goal.yaml], set: {strategy.action_samples: 4}}
  - {name: with_action_scaling_wo_joint_scoring, include: [strategies/etts_goal.yaml], set: {strategy.action_samples: 4, strategy.joint_scoring: false}}
  # the composed strategy's rows: `etts_grounded_zero_shot` (the default's headline arm) with one knob changed
  - {name: wo_feedback_grounded_zero_shot, include: [strategies/etts_goal.yaml, policies/goal_grounded_zero_shot.yaml], set: {action_verifier: {type: none}, strategy.feedback: false}}
  - {name: wo_reasoning_scaling_grounded_zero_shot, include: [strategies/etts_goal.yaml, policies/goal_grounded_zero_shot.yaml], set: {action_verifier: {type: none}, strategy.reasoning_samples: 1}}
  - {name: with_action_scaling_grounded_zero_shot, include: [strategies/etts_goal.yaml, policies/goal_grounded_zero_shot.yaml], set: {strategy.action_samples: 4}}
  # ... and without the grounding: the same zero-shot judges over the plain policy
  - {name: wo_grounding_zero_shot, include: [strategies/etts_goal.yaml, policies/goal_zero_shot.yaml], set: {action_verifier: {type: none}}}
