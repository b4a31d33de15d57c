# Gate: the oracle ceiling (`oracle_ceiling.yaml`) of a LIBERO-Goal policy trained on the canonical
# instructions, on LIBERO-Plus's rewritten instructions (`language` category): the first 10 rewrites of
# each of the six pick-and-place tasks (1, 2, 4, 6, 8, 9), one episode each (the task's own init state).
# The policy is given on the command line:
#   etts run experiments/goal_plus_gate --set all_arms.policy.checkpoint=DIR/model --runner ray --workers 2
# (docs/experiments/goal-paraphrase-gate.md).
include: ../oracle_ceiling.yaml
name: goal_plus_gate
env: {type: libero_plus, suite: libero_goal, category: language}
first_episode: 0
episodes: 1
tasks:
  - libero_goal/1144
  - libero_goal/1145
  - libero_goal/1146
  - libero_goal/1147
  - libero_goal/1148
  - libero_goal/1149
  - libero_goal/1150
  - libero_goal/1151
  - libero_goal/1152
  - libero_goal/1153
  - libero_goal/1163
  - libero_goal/1164
  - libero_goal/1165
  - libero_goal/1166
  - libero_goal/1167
  - libero_goal/1168
  - libero_goal/1169
  - libero_goal/1170
  - libero_goal/1171
  - libero_goal/1172
  - libero_goal/1252
  - libero_goal/1253
  - libero_goal/1254
  - libero_goal/1255
  - libero_goal/1256
  - libero_goal/1257
  - libero_goal/1258
  - libero_goal/1259
  - libero_goal/1260
  - libero_goal/1261
  - libero_goal/1335
  - libero_goal/1336
  - libero_goal/1337
  - libero_goal/1338
  - libero_goal/1339
  - libero_goal/1340
  - libero_goal/1341
  - libero_goal/1342
  - libero_goal/1343
  - libero_goal/1344
  - libero_goal/1423
  - libero_goal/1424
  - libero_goal/1425
  - libero_goal/1426
  - libero_goal/1427
  - libero_goal/1428
  - libero_goal/1429
  - libero_goal/1430
  - libero_goal/1431
  - libero_goal/1432
  - libero_goal/1458
  - libero_goal/1459
  - libero_goal/1460
  - libero_goal/1461
  - libero_goal/1462
  - libero_goal/1463
  - libero_goal/1464
  - libero_goal/1465
  - libero_goal/1466
  - libero_goal/1467
