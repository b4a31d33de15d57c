"""LIBERO oracle verifiers and advisor: the scripted expert's judgement from privileged state.

They answer "how much could E-TTS gain with a perfect verifier?" for a given policy: an arm with
`libero_oracle` in place of a trained model is the upper bound of that module, and the gap to the
trained model is what better training could still buy. They read `Observation.privileged` (object
poses, gripper state, the goal), so they are diagnostics, never part of a deployable configuration.

At every call the expert takes over at the current state (`etts.envs.libero.labels.expert_now`: a
fresh, resuming expert, so the answer depends on the state alone) and says which subtask, move and
action it would take now:

- `libero_oracle` reasoning verifier: P(yes) = 0.05 + 0.9 · [plan and subtask right] · (0.3 + 0.7 ·
  move agreement), where move agreement is 1 for the same move, the overlap of the direction words
  for two translations (`move forward left` against `move left`: 0.5) and 0 otherwise. A trace with
  the wrong plan or subtask scores 0.05, one with the right subtask and the wrong move 0.32 (below
  the default η = 0.4), the right subtask and move 0.95. The plan is checked when the trace states
  one (`plan: false` checks the subtask and move only): tasks that share a first subtask (LIBERO-Goal's
  "put the wine bottle on the rack" and "... on top of the cabinet" both start by moving to the
  bottle) differ in the plan alone.
- `libero_oracle` action verifier: raw S_a = −(‖Δ translation‖ + 0.5 ‖Δ rotation‖ + [gripper
  open/close differs]) against the expert's action, in action units.
- `libero_oracle` advisor: the critique the embedded advisor is trained to write
  (`etts.models.critique`), against the expert's subtask and move; when the trace's plan is not the
  expert's it first states the expert's plan (`plan: false` leaves that out).

Each takes `noise` (std of Gaussian noise on the score, seeded by what is scored) for a less
reliable oracle. Defined for plans of one pick-and-place (LIBERO-Object, LIBERO-Spatial); other
tasks raise a ValueError that names the plan.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from etts.config import knob
from etts.models.critique import same_plan
from etts.registry import ACTION_VERIFIERS, ADVISORS, REASONING_VERIFIERS
from etts.types import HistoryEntry, Observation, Reasoning, Rejected
from etts.verifiers.base import ActionVerifierConfig, AdvisorConfig, ReasoningVerifierConfig
from etts.verifiers.scripted import _noise_rng as _rng  # noise seeded by what is scored

_GRIPPER_MOVES = ("close gripper", "open gripper")


def _expert(obs: Observation) -> dict[str, Any]:
    from etts.envs.libero.labels import expert_now  # mujoco-backed scene helpers: imported on use

    return expert_now(obs)


def move_agreement(got: str, want: str) -> float:
    """1 for the same move; for two translations, the overlap (Jaccard) of their direction words; else 0.

    >>> move_agreement("move forward left", "move left")
    0.5
    """
    if got == want:
        return 1.0
    if not (got.startswith("move ") and want.startswith("move ")) or got in _GRIPPER_MOVES or want in _GRIPPER_MOVES:
        return 0.0
    a, b = set(got.split()[1:]), set(want.split()[1:])
    return len(a & b) / len(a | b)


@REASONING_VERIFIERS.register("libero_oracle")
@dataclass
class LiberoReasoningOracleConfig(ReasoningVerifierConfig):
    """P(yes) from the trace's plan, subtask and move against the LIBERO expert's at this state (privileged).

    Attributes:
        noise: std of Gaussian noise added to P(yes) (a less reliable oracle).
        plan: a trace that states a plan other than the expert's is wrong (as a wrong subtask is).
    """

    noise: float = knob(0.0, ge=0.0)
    seed: int = knob(0, ge=0)
    plan: bool = knob(True, doc="also check the trace's plan (when it states one) against the expert's")

    def build(self, **context: Any) -> LiberoReasoningOracle:
        return LiberoReasoningOracle(self.noise, self.seed, self.plan)

    def reads_history(self) -> bool:
        return False


class LiberoReasoningOracle:
    uses_history = False  # judged against the expert at this state

    def __init__(self, noise: float, seed: int, plan: bool = True) -> None:
        self.noise, self.seed, self.plan = noise, seed, plan

    def score(
        self, obs: Observation, instruction: str, reasonings: Sequence[Reasoning], history: Sequence[HistoryEntry]
    ) -> np.ndarray:
        want = _expert(obs)
        out = []
        for r in reasonings:
            right = str(r.fields.get("subtask", "")) == want["subtask"]
            if self.plan and r.fields.get("plan"):
                right = right and same_plan(r.fields["plan"], want["plan"])
            p = 0.05 + 0.9 * right * (0.3 + 0.7 * move_agreement(str(r.fields.get("move", "")), want["move"]))
            if self.noise > 0:
                p += _rng(self.seed, obs.step, r.text.encode()).normal(0.0, self.noise)
            out.append(p)
        return np.clip(np.asarray(out, dtype=float), 0.01, 0.99)


@ACTION_VERIFIERS.register("libero_oracle")
@dataclass
class LiberoActionOracleConfig(ActionVerifierConfig):
    """Raw S_a = −(distance to the LIBERO expert's action at this state) (privileged).

    Attributes:
        noise: std of Gaussian noise added to the raw score.
    """

    noise: float = knob(0.0, ge=0.0)
    seed: int = knob(1, ge=0)

    def build(self, **context: Any) -> LiberoActionOracle:
        return LiberoActionOracle(self.noise, self.seed)


class LiberoActionOracle:
    def __init__(self, noise: float, seed: int) -> None:
        self.noise, self.seed = noise, seed

    def score(self, obs: Observation, instruction: str, reasoning: Reasoning | None, actions: np.ndarray) -> np.ndarray:
        want = np.asarray(_expert(obs)["action"], dtype=float)
        acts = np.asarray(actions, dtype=float).reshape(len(actions), -1)
        err = (
            np.linalg.norm(acts[:, :3] - want[:3], axis=1)
            + 0.5 * np.linalg.norm(acts[:, 3:6] - want[3:6], axis=1)
            + (np.sign(acts[:, 6]) != np.sign(want[6]))
        )
        out = -err
        if self.noise > 0:
            rng = _rng(self.seed, obs.step, np.ascontiguousarray(acts).tobytes())
            out = out + rng.normal(0.0, self.noise, size=len(acts))
        return out


@ADVISORS.register("libero_oracle")
@dataclass
class LiberoAdvisorOracleConfig(AdvisorConfig):
    """The embedded advisor's critique, written against the LIBERO expert's subtask and move (privileged).

    Attributes:
        plan: when the criticised trace's plan is not the expert's, the critique first states the
            expert's plan (`etts.models.critique.critique(..., plan=True)`), which an embedded policy
            with `feedback_steering: constrain` then fixes.
    """

    plan: bool = knob(True, doc="state the expert's plan when the trace's plan is wrong")

    def build(self, **context: Any) -> LiberoAdvisorOracle:
        return LiberoAdvisorOracle(self.plan)

    def reads_history(self) -> bool:
        return False


class LiberoAdvisorOracle:
    uses_history = False

    def __init__(self, plan: bool = True) -> None:
        self.plan = plan

    def feedback(self, rejected: Rejected) -> str:
        from etts.models.critique import critique

        return critique(_expert(rejected.obs), rejected.pair.reasoning.fields, plan=self.plan)
