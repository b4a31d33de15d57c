# The LIBERO-Object negative control's larger preset: its models on 50 bundled init states per task, with every strategy
# and every ablation row of the paper's table (each = etts with the one knob of ablations/<row>.yaml) (E-TTS at the embedded budget; `etts_paper` = the
# paper's M=N=20, Δ=10). Hours on 2 cores; use `--runner ray --workers N` on a bigger machine.
include: components/libero_object.yaml
name: libero_object_full
episodes: 50
baseline: base
arms:
  - {name: base, include: [strategies/base.yaml]}
  - {name: base_greedy, include: [strategies/base.yaml], set: {policy.reasoning_temperature: 0.0, policy.action_temperature: 0.0}}
  - {name: best_of_n, include: [strategies/best_of_n_embedded.yaml]}
  - {name: robomonkey, include: [strategies/robomonkey_embedded.yaml]}
  - {name: wo_feedback, include: [strategies/etts_embedded.yaml], set: {strategy.feedback: false}}
  - {name: wo_reasoning_scaling, include: [strategies/etts_embedded.yaml], set: {strategy.reasoning_samples: 1}}
  - {name: wo_action_scaling, include: [strategies/etts_embedded.yaml], set: {strategy.action_samples: 1}}
  - {name: wo_joint_scoring, include: [strategies/etts_embedded.yaml], set: {strategy.joint_scoring: false}}
  - {name: wo_history, include: [strategies/etts_embedded.yaml], set: {strategy.history: 0}}
  - {name: wo_epsilon_greedy, include: [strategies/etts_embedded.yaml], set: {strategy.epsilon: 0.0}}
  - {name: etts, include: [strategies/etts_embedded.yaml]}
  - {name: etts_paper, include: [strategies/etts.yaml]}
