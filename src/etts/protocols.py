"""The seams of etts: every pluggable component satisfies one of these Protocols.

Nothing here has behaviour. Implementations live in `policies/`, `verifiers/`, `envs/` and
`eval/`; the engine (`engine/`) only talks to these interfaces.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from etts.types import HistoryEntry, Observation, Prompt, Reasoning, Rejected, Scores, StepResult, TaskSpec


@runtime_checkable
class Policy(Protocol):
    """Anything that maps observations to actions (openpi's `BasePolicy` shape).

    `act` returns one action (D,) or an action chunk (H, D). `TTSPolicy` is itself a Policy.
    """

    def reset(self) -> None: ...

    def act(self, obs: Observation) -> np.ndarray: ...


@runtime_checkable
class ReasoningPolicy(Protocol):
    """A reasoning VLA: samples reasoning traces, then actions conditioned on one trace.

    Attributes:
        reasoning_format: the format of the traces it emits (`ecot`, `molmoact`, `er1`, `text`...).
        action_dim: dimension of one action.

    Optional attributes, read with `getattr`: `required_cameras` (camera names the policy cannot
    run without; default none) and `action_horizon` (actions per observation, 1 for per-step
    policies; default unknown), read by `etts serve`; `gripper_range: (a, b)`, the two values of its
    gripper dimension (RoboMonkey's majority vote splits at their midpoint; default LIBERO's (-1, 1)).
    """

    reasoning_format: str
    action_dim: int

    def reset(self) -> None: ...

    def sample_reasoning(
        self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator
    ) -> list[Reasoning]:
        """Samples `n` reasoning traces c ~ p(c | O, I') (temperature sampling)."""
        ...

    def sample_actions(
        self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        """Samples `n` actions a ~ p(a | c, O, I') for one trace; returns (n, D) or (n, H, D)."""
        ...


@runtime_checkable
class ReasoningVerifier(Protocol):
    """V_c: scores reasoning traces with P(yes) in [0, 1], aware of the history buffer."""

    def score(
        self,
        obs: Observation,
        instruction: str,
        reasonings: Sequence[Reasoning],
        history: Sequence[HistoryEntry],
    ) -> np.ndarray | Scores:
        """Returns one score per trace, shape (len(reasonings),); a `Scores` when some are
        failures (an answer that does not parse, a backend error) rather than verdicts."""
        ...


@runtime_checkable
class ActionVerifier(Protocol):
    """V_a: a reward model scoring candidate actions (raw, unbounded scores)."""

    def score(
        self, obs: Observation, instruction: str, reasoning: Reasoning | None, actions: np.ndarray
    ) -> np.ndarray | Scores:
        """Returns one raw score per action, shape (len(actions),), in one batched call (a
        `Scores` to flag failures); a non-finite score counts as a failure."""
        ...


@runtime_checkable
class FeedbackAdvisor(Protocol):
    """Writes corrective feedback F for the best pair of a rejected batch."""

    def feedback(self, rejected: Rejected) -> str | None:
        """Returns the raw generated feedback text for `rejected` (the batch's best pair, its
        scores, O_t, the original I and H_t) (cleaning happens in the engine), or None when
        the advisor has nothing to add: the next batch then gets the plain instruction, and no
        feedback is recorded (an empty or garbled text is recorded as unusable feedback)."""
        ...


@runtime_checkable
class Env(Protocol):
    """An episodic environment with named tasks and seeded, reproducible resets."""

    def tasks(self) -> list[TaskSpec]: ...

    def reset(self, task: str, episode: int, seed: int) -> Observation: ...

    def step(self, action: np.ndarray) -> StepResult: ...

    def close(self) -> None: ...
