"""`tabletop_scripted`: a scripted *reasoning* policy for the tabletop env.

It stands in for a reasoning VLA in tests, tutorials and engine benchmarks. Like a real one, its
reasoning (target object, subtask, target point) is sometimes wrong and its actions are noisy,
and its actions follow its reasoning — so choosing better reasoning gives better actions. It reads
the simulator's privileged state to know the scene; it is a scripted component, not a model.

Feedback steers it: when the prompt's feedback names a block or bowl colour, the next trace
targets that object with probability `feedback_follow`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from etts.config import knob
from etts.envs.tabletop import BOWL_RADIUS, REACH, move_phrase, subgoal
from etts.policies.base import PolicyConfig
from etts.registry import POLICIES
from etts.types import Observation, Prompt, Reasoning


@POLICIES.register("tabletop_scripted")
@dataclass
class TabletopScriptedConfig(PolicyConfig):
    """Noise model of the scripted reasoning policy.

    Attributes:
        p_wrong_object: probability a trace targets a distractor block.
        p_wrong_bowl: probability a trace targets a distractor bowl.
        point_noise: std of the target point in the reasoning (table units).
        action_noise: std of the action's motion around the reasoning's direction.
        p_gripper_flip: probability an action's gripper command is inverted.
        feedback_follow: probability a trace targets the object named by feedback.
    """

    p_wrong_object: float = knob(0.4, ge=0.0, le=1.0)
    p_wrong_bowl: float = knob(0.2, ge=0.0, le=1.0)
    point_noise: float = knob(0.03, ge=0.0)
    action_noise: float = knob(0.02, ge=0.0)
    p_gripper_flip: float = knob(0.08, ge=0.0, le=1.0)
    feedback_follow: float = knob(0.85, ge=0.0, le=1.0)

    def build(self, **context: Any) -> TabletopScriptedPolicy:
        return TabletopScriptedPolicy(self)


def named_in(feedback: str | None, kind: str, names: list[str]) -> str | None:
    if not feedback:
        return None
    for m in re.finditer(rf"\b({'|'.join(map(re.escape, names))}) {kind}\b", feedback.lower()):
        return m.group(1)
    return None


class TabletopScriptedPolicy:
    """Implements `etts.protocols.ReasoningPolicy` for the tabletop env."""

    reasoning_format = "tabletop"
    action_dim = 3

    def __init__(self, config: TabletopScriptedConfig | None = None) -> None:
        self.config = config or TabletopScriptedConfig()

    def reset(self) -> None:
        pass

    def _choose(self, true: str, names: list[str], p_wrong: float, hint: str | None, rng: np.random.Generator) -> str:
        if hint is not None and hint in names and rng.random() < self.config.feedback_follow:
            return hint
        others = [n for n in names if n != true]
        if others and rng.random() < p_wrong:
            return str(others[int(rng.integers(len(others)))])
        return true

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        priv = obs.privileged
        blocks, bowls = list(priv["blocks"]), list(priv["bowls"])
        hint_block = named_in(prompt.feedback, "block", blocks)
        hint_bowl = named_in(prompt.feedback, "bowl", bowls)
        out = []
        for _ in range(n):
            block = self._choose(priv["target_block"], blocks, self.config.p_wrong_object, hint_block, rng)
            bowl = self._choose(priv["target_bowl"], bowls, self.config.p_wrong_bowl, hint_bowl, rng)
            out.append(self._reasoning(obs, block, bowl, rng))
        return out

    def _reasoning(self, obs: Observation, block: str, bowl: str, rng: np.random.Generator) -> Reasoning:
        priv = obs.privileged
        kind, target = subgoal(priv, block, bowl)
        point = np.clip(target + rng.normal(0.0, self.config.point_noise, size=2), 0.0, 1.0)
        move = move_phrase(point - np.asarray(priv["gripper"]))
        subtask = f"pick up the {block} block" if kind == "pick" else f"place the {block} block in the {bowl} bowl"
        px = [round(float(v) * 256) for v in point]
        text = (
            f"TASK: {obs.instruction}. PLAN: pick up the {block} block, place it in the {bowl} bowl. "
            f"SUBTASK: {subtask}. MOVE: {move}. GRIPPER POSITION: [{px[0]}, {px[1]}]"
        )
        fields = {
            "task": obs.instruction,
            "plan": f"pick up the {block} block, place it in the {bowl} bowl",
            "subtask": subtask,
            "move": move,
            "target_object": block,
            "target_bowl": bowl,
            "kind": kind,
            "target_point": point,
            "points": [px],
        }
        return Reasoning(text=text, format="tabletop", fields=fields)

    def sample_actions(
        self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        priv = obs.privileged
        d = float(priv["max_delta"])
        grip = np.asarray(priv["gripper"])
        f = reasoning.fields
        point = np.asarray(f.get("target_point", grip))
        dist = float(np.linalg.norm(point - grip))
        if f.get("kind") == "pick":
            if priv["held"] is not None:
                g, move = -1.0, np.zeros(2)
            else:
                g = 1.0 if dist <= REACH * 0.8 else -1.0
                move = np.zeros(2) if g > 0 else np.clip(point - grip, -d, d)
        else:
            g = -1.0 if dist <= BOWL_RADIUS * 0.5 else 1.0
            move = np.clip(point - grip, -d, d) if g > 0 else np.zeros(2)
        acts = np.empty((n, 3))
        acts[:, :2] = move + rng.normal(0.0, self.config.action_noise, size=(n, 2))
        flips = rng.random(n) < self.config.p_gripper_flip
        acts[:, 2] = np.where(flips, -g, g)
        return acts
