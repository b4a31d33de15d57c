# Components on the tabletop env: scripted reasoning policy, noisy oracle verifiers and advisor (fast, for tests and tutorials)
name: tabletop
env:
  type: tabletop
  max_steps: 60
policy:
  type: tabletop_scripted
  p_wrong_object: 0.5
  action_noise: 0.04
verifier:
  type: tabletop_oracle
  noise: 0.25
action_verifier:
  type: tabletop_oracle
  noise: 1.5
advisor:
  type: tabletop_oracle
episodes: 8
include: strategies/etts.yaml
# tabletop episodes are ~50 steps, so verify every 2nd step instead of the paper's Δ=10 for LIBERO
all_arms:
  strategy.interval: 2
