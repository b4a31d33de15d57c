"""`scene_consistency`: a reasoning verifier that judges whether a trace fits the scene.

The plan-grounding judge (`plan_grounded`) reads the instruction and scores a trace's plan; it
cannot tell a right plan at the wrong step (a subtask already done, a move away from the object,
boxes where no object is). This verifier judges those fields from the images and proprio with a
reasoning VLA trained on demonstrations (`etts train policy`; a separately trained model, not the
policy being verified): S_c = (exp of the mean over the scored fields of log p(the trace's value) −
log max p)^power, given the trace's own plan and earlier fields (`etts.models.consistency`). Its
instruction input reaches the model's plan head only, which it does not score, so with a
`--text-scope plan` model it reads no language at all. Put under `plan_grounded`
(`verifier: {type: plan_grounded, base: {type: scene_consistency, ...}}`) the two cover the whole
trace. Reads images, proprio and the trace; no privileged state, no history.

`action_verifier: {type: scene_action, model: ...}` asks the same kind of model about actions: each
candidate's log-likelihood under its action head given the candidate's trace (or minus its distance
to the head's expected action), a learned model of the demonstrator's action. With a model whose
action head `etts train scene-action` taught the expert's actions at the policy's own closed-loop
states, and `trace: own`, it is a learned model of the expert where the policy actually is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from etts.config import knob
from etts.registry import ACTION_VERIFIERS, REASONING_VERIFIERS
from etts.types import HistoryEntry, Observation, Reasoning, Scores
from etts.verifiers.base import ActionVerifierConfig, ReasoningVerifierConfig

ALLOWED_FIELDS = ("subtask", "subtask_reasoning", "move", "points", "boxes")


class _Features:
    """The model's features of the last observation seen (a decision scores its batches, and an
    action verifier its traces, on one observation)."""

    model: Any
    _cache: tuple[Any, Any] | None = None

    def features(self, obs: Observation, instruction: str) -> Any:
        from etts.models.consistency import observation_features

        # the observation itself is kept, so a later one cannot be taken for it
        if self._cache is None or self._cache[0][0] is not obs or self._cache[0][1:] != (obs.step, instruction):
            self._cache = ((obs, obs.step, instruction), observation_features(self.model, obs, instruction))
        return self._cache[1]


class SceneConsistencyVerifier(_Features):
    """Implements `etts.protocols.ReasoningVerifier` over a loaded reasoning VLA (no history)."""

    uses_history = False

    def __init__(self, config: SceneConsistencyVerifierConfig, model: Any) -> None:
        import torch

        self.config, self.model = config, model.eval()
        torch.set_num_threads(config.threads)

    def score(
        self, obs: Observation, instruction: str, reasonings: Sequence[Reasoning], history: Sequence[HistoryEntry]
    ) -> Scores:
        """One score per trace; a trace without parsed fields is a failure (scored 0), not a verdict."""
        from etts.models.consistency import consistency

        n = len(reasonings)
        ok = np.array([bool(r.fields) for r in reasonings], dtype=bool)
        values = np.zeros(n)
        if ok.any():
            got = consistency(self.model, obs, instruction, [r.fields for r in reasonings if r.fields], self.config.fields,
                              self.features(obs, instruction))
            values[ok] = np.clip(got, 0.0, 1.0) ** self.config.power
        notes = () if ok.all() else ("a trace without parsed fields",)
        return Scores(values, ok, notes)


@REASONING_VERIFIERS.register("scene_consistency")
@dataclass
class SceneConsistencyVerifierConfig(ReasoningVerifierConfig):
    """A reasoning verifier that scores how likely a reasoning VLA finds a trace's fields in the scene.

    Attributes:
        model: a reasoning-VLA folder written by `etts train policy` (`<out>/model`, or an `etts:`
            path to shipped weights).
        fields: the trace fields judged, a subset of subtask, subtask_reasoning, move, points, boxes.
        power: exponent of the score (0 switches it off; below 1 softens it).
        threads: torch intra-op threads.
    """

    model: str = ""
    fields: list[str] = field(default_factory=lambda: list(ALLOWED_FIELDS))
    power: float = knob(1.0, ge=0, doc="exponent of the consistency score")
    threads: int = knob(1, ge=1, doc="torch threads")

    def __post_init__(self) -> None:
        bad = [f for f in self.fields if f not in ALLOWED_FIELDS]
        if bad or not self.fields:
            raise ValueError(f"fields must be a non-empty subset of {', '.join(ALLOWED_FIELDS)}; got {list(self.fields)}")

    def build(self, **context: Any) -> SceneConsistencyVerifier:
        """Loads the model (imports torch)."""
        return SceneConsistencyVerifier(self, _load(self.model, "verifier.model"))

    def reads_history(self) -> bool:
        return False


def _load(model: str, key: str) -> Any:
    if not model:
        raise ValueError(f"{key} must name a reasoning-VLA folder written by `etts train policy` (<out>/model)")
    from etts.models.checkpoint import load_model
    from etts.weights import resolve

    return load_model(resolve(model))


class SceneActionVerifier(_Features):
    """Implements `etts.protocols.ActionVerifier` over a loaded reasoning VLA."""

    def __init__(self, config: SceneActionVerifierConfig, model: Any) -> None:
        import torch

        self.config, self.model = config, model.eval()
        torch.set_num_threads(config.threads)

    def score(self, obs: Observation, instruction: str, reasoning: Reasoning | None, actions: np.ndarray) -> np.ndarray:
        """One raw score per action (higher is better), in one batched call."""
        from etts.models.consistency import action_scores

        own = self.config.trace == "own" or reasoning is None or not reasoning.fields
        trace = None if own else dict(reasoning.fields)  # type: ignore[union-attr]
        return action_scores(self.model, obs, instruction, trace, np.asarray(actions), self.config.mode,
                             self.features(obs, instruction))


@ACTION_VERIFIERS.register("scene_action")
@dataclass
class SceneActionVerifierConfig(ActionVerifierConfig):
    """An action verifier that scores actions by a reasoning VLA's action head (a model of the demonstrator).

    Attributes:
        model: a reasoning-VLA folder written by `etts train policy` (`<out>/model`, or `etts:` weights).
        mode: `likelihood`, the mean log-probability of each action dimension's bin given the trace;
            `distance`, minus the mean squared distance to the head's expected action.
        trace: the trace the head is conditioned on: `candidate`, the one the action was sampled
            under (the model as the demonstrator would act on that trace); `own`, the model's own
            most likely trace in this scene (the model as the expert: what `etts train
            scene-action` trains, so a model from it is scored with `own`).
        threads: torch intra-op threads.
    """

    model: str = ""
    mode: Literal["likelihood", "distance"] = knob("likelihood", doc="log-likelihood of the action's bins, or minus the distance to the expected action")
    trace: Literal["candidate", "own"] = knob("candidate", doc="condition on the candidate's trace or on the model's own")
    threads: int = knob(1, ge=1, doc="torch threads")

    def build(self, **context: Any) -> SceneActionVerifier:
        """Loads the model (imports torch)."""
        return SceneActionVerifier(self, _load(self.model, "action_verifier.model"))
