# The base policy alone: one reasoning and one action per step
strategy:
  type: base
