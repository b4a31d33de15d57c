# Components of the LIBERO-Goal setting under LIBERO-Plus's rewritten instructions (`language`
# category), shipped in etts/weights/libero_goal (how each was made: docs/embedded-default.md):
#   policy           the in-house reasoning VLA, trained on LIBERO-Goal demonstrations with the
#                    canonical instructions only; only its plan head reads the instruction
#                    (`--text-scope plan`), so a paraphrase it cannot read shows as a wrong plan
#                    in its trace, and a plan in the trace steers its actions;
#   verifier         a plan-grounding model trained on rewrites the policy never saw (`train` and
#                    `tune` splits) judges the plan, a separately trained plan-scoped reasoning VLA
#                    judges the rest of the trace in the scene (`scene_consistency`):
#                    S_c = P(the trace's plan | instruction) / max P x exp(mean log p(field) / max p);
#   advisor          the plan-grounding model's critique of a rejected trace: "The plan should be: X";
#   action_verifier  a model of the expert where the policy actually is: the scene-consistency
#                    model with its action head taught the scripted expert's actions at the policy's
#                    own closed-loop states (`etts train scene-action`); an action scores minus its
#                    distance to that head's expected action under the model's own trace. Used by
#                    RoboMonkey and the rows that scale actions.
# E-TTS at the LIBERO-Goal budget (strategies/etts_goal.yaml) unless an arm includes another strategy.
# Episodes are the `eval` rewrites (never used for training or tuning), init state 0 of each task as
# LIBERO-Plus evaluates.
include: strategies/etts_goal.yaml
name: libero_goal_plus
env: {type: libero_plus, suite: libero_goal, category: language}
policy:
  type: embedded_ecot
  checkpoint: etts:weights/libero_goal/policy
  reasoning_temperature: 1.0
  action_temperature: 1.0
  feedback_steering: constrain
verifier:
  type: plan_grounded
  model: etts:weights/libero_goal/plan_grounding
  base: {type: scene_consistency, model: etts:weights/libero_goal/consistency}
advisor:
  type: plan_grounded
  model: etts:weights/libero_goal/plan_grounding
  min_confidence: 0.5
  base: {type: none}
action_verifier:
  type: scene_action
  model: etts:weights/libero_goal/action_expert
  mode: distance
  trace: own
first_episode: 0
episodes: 1
tasks: []
