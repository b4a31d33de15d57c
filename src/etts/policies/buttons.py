"""`tabletop_buttons_scripted`: a scripted reasoning policy for the `tabletop_buttons` env.

A memoryless stand-in for a reasoning VLA on a task whose progress the scene does not show: each
trace names the button it works on, the right one (the next of the sequence) with probability
1 - `p_wrong_step`, else another button of the sequence, as a policy that cannot see how far it
got would; its actions follow its trace. Feedback naming a "<colour> button" steers the next
trace to that button with probability `feedback_follow`. It reads the simulator's privileged state
to know the scene (a scripted component, not a model).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from etts.config import knob
from etts.envs.buttons import PRESS_RADIUS
from etts.envs.tabletop import move_phrase
from etts.policies.base import PolicyConfig
from etts.policies.tabletop import named_in
from etts.registry import POLICIES
from etts.types import Observation, Prompt, Reasoning


@POLICIES.register("tabletop_buttons_scripted")
@dataclass
class TabletopButtonsScriptedConfig(PolicyConfig):
    """Noise model of the scripted button-sequence policy.

    Attributes:
        p_wrong_step: probability a trace works on another button of the sequence than the next.
        point_noise: std of the target point in the reasoning (table units).
        action_noise: std of the action's motion around the reasoning's direction.
        feedback_follow: probability a trace targets the button named by feedback.
    """

    p_wrong_step: float = knob(0.4, ge=0.0, le=1.0)
    point_noise: float = knob(0.01, ge=0.0)
    action_noise: float = knob(0.01, ge=0.0)
    feedback_follow: float = knob(0.85, ge=0.0, le=1.0)

    def build(self, **context: Any) -> TabletopButtonsScriptedPolicy:
        return TabletopButtonsScriptedPolicy(self)


class TabletopButtonsScriptedPolicy:
    """Implements `etts.protocols.ReasoningPolicy` for the `tabletop_buttons` env."""

    reasoning_format = "buttons"
    action_dim = 3
    action_horizon = 1

    def __init__(self, config: TabletopButtonsScriptedConfig | None = None) -> None:
        self.config = config or TabletopButtonsScriptedConfig()

    def reset(self) -> None:
        pass

    def _choose(self, obs: Observation, hint: str | None, rng: np.random.Generator) -> str:
        priv = obs.privileged
        seq = list(priv["sequence"])
        if hint is not None and hint in priv["buttons"] and rng.random() < self.config.feedback_follow:
            return hint
        right = seq[min(int(priv["progress"]), len(seq) - 1)]
        others = [b for b in seq if b != right]
        if others and rng.random() < self.config.p_wrong_step:
            return str(others[int(rng.integers(len(others)))])
        return right

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        hint = named_in(prompt.feedback, "button", list(obs.privileged["buttons"]))
        return [self._reasoning(obs, self._choose(obs, hint, rng), rng) for _ in range(n)]

    def _reasoning(self, obs: Observation, button: str, rng: np.random.Generator) -> Reasoning:
        priv = obs.privileged
        target = np.asarray(priv["buttons"][button])
        point = np.clip(target + rng.normal(0.0, self.config.point_noise, size=2), 0.0, 1.0)
        move = move_phrase(point - np.asarray(priv["gripper"]))
        px = [round(float(v) * 256) for v in point]
        plan = ", then ".join(f"press the {b} button" for b in priv["sequence"])
        text = (f"TASK: {obs.instruction}. PLAN: {plan}. SUBTASK: press the {button} button. MOVE: {move}. "
                f"GRIPPER POSITION: [{px[0]}, {px[1]}]")
        fields = {"task": obs.instruction, "plan": plan, "subtask": f"press the {button} button", "move": move,
                  "target": button, "kind": "press", "target_point": point, "points": [px]}
        return Reasoning(text=text, format="buttons", fields=fields)

    def sample_actions(
        self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        priv = obs.privileged
        d = float(priv["max_delta"])
        grip = np.asarray(priv["gripper"])
        point = np.asarray(reasoning.fields.get("target_point", grip))
        closed = float(np.asarray(obs.state)[2]) > 0
        at = float(np.linalg.norm(point - grip)) <= 0.5 * PRESS_RADIUS
        # at the button: press (close) once; closed anywhere else: open first, then move
        g, move = (1.0, np.zeros(2)) if at and not closed else (-1.0, np.zeros(2) if closed else np.clip(point - grip, -d, d))
        acts = np.empty((n, 3))
        acts[:, :2] = move + rng.normal(0.0, self.config.action_noise, size=(n, 2))
        acts[:, 2] = g
        return acts
