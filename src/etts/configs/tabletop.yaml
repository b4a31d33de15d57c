# Components on the tabletop env: scripted reasoning policy, oracle verifiers and advisor (fast, for tests and tutorials)
name: tabletop
env:
  type: tabletop
policy:
  type: tabletop_scripted
verifier:
  type: tabletop_oracle
action_verifier:
  type: tabletop_oracle
advisor:
  type: tabletop_oracle
episodes: 5
include: strategies/etts.yaml
