"""What a preset resolves to and builds: the run config (`plan`: arms × tasks × episodes, each arm a
`RunConfig`), its sweeps (`sweep`), and the `TTSPolicy` an arm builds (`build`: `load_policy`).

Below the evaluation, serving and benchmark packages, which all build policies from presets."""
