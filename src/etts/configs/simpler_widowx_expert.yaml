# The scripted pick-and-place expert (privileged state) on SimplerEnv's Bridge layout: the success
# ceiling of the four WidowX tasks in this install (24 object configurations each, SimplerEnv's
# success at the last step). `etts run simpler_widowx_expert` (docs/simplerenv.md#scripted-expert).
name: simpler_widowx_expert
env:
  type: simpler
  image_size: 64  # the expert reads no image
policy:
  type: simpler_expert
strategy:
  type: base
tasks: []
episodes: 24
baseline: expert
arms:
  - {name: expert}
