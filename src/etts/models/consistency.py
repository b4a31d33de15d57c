"""How well a trace fits the scene, as a reasoning VLA sees it: the teacher-forced judgement behind
the `scene_consistency` reasoning verifier.

A reasoning VLA (`etts.models.reasoning_vla`) predicts every field of an E-CoT trace from the
images, the proprio and the fields before it. Read the other way, it says how likely a given trace's
subtask, subtask reasoning, move, gripper points and object boxes are in this scene once its plan
is fixed: a subtask the gripper has already finished, a move away from the object or boxes where
no object is are unlikely. Each field's judgement is its log-probability relative to the field's
most likely value (0 when the trace has the model's own choice), averaged over the field's tokens
(ten point coordinates, four corners per box); the trace's score is the exponential of the mean over
the scored fields, in (0, 1].

The same model's action head judges actions: `action_scores` gives each candidate action the mean
over its dimensions of log p(its bin | scene, trace) (`likelihood`), or minus its squared distance to
the head's expected action (`distance`), the head being a model of the demonstrator's action.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from etts.models.images import resize
from etts.models.reasoning_vla import ReasoningVLA
from etts.models.vocab import REASONING_FIELDS, encode_labels
from etts.types import Observation

FIELDS = ("subtask", "subtask_reasoning", "move", "points", "boxes")
FLOOR = -30.0  # a value the model rules out (a subtask outside the plan) counts as this log ratio


Images = np.ndarray | Sequence[np.ndarray]
"""B uint8 (H, W, 3) images: an array (B, H, W, 3) or a sequence of arrays."""


def batch_features(model: ReasoningVLA, agentview: Images, wrist: Images, states: np.ndarray,
                   instructions: Sequence[str] | np.ndarray, feedback: Sequence[str] | None = None) -> torch.Tensor:
    """The model's features (B, feature_dim) of B observations: agentview and wrist images resized
    as in training, the first 8 proprio values, the instructions and feedback (none: empty)."""
    s = model.config.image_size
    imgs = [torch.from_numpy(np.stack([resize(np.asarray(im), s) for im in cam])) for cam in (agentview, wrist)]
    state = torch.as_tensor(np.asarray(states, dtype=np.float32)[:, :8])
    texts = [str(t) for t in instructions]
    with torch.no_grad():
        return model.encode(imgs[0], imgs[1], state, texts, list(feedback) if feedback is not None else [""] * len(texts))


def observation_features(model: ReasoningVLA, obs: Observation, instruction: str, feedback: str = "") -> torch.Tensor:
    """The model's features (1, feature_dim) of one observation (`batch_features` of one)."""
    return batch_features(model, [obs.images["agentview"]], [obs.images["wrist"]], np.asarray(obs.state)[None],
                          [instruction], [feedback])


def trace_indices(model: ReasoningVLA, traces: Sequence[Mapping[str, Any]]) -> dict[str, torch.Tensor]:
    """E-CoT fields of any traces -> the model's label indices (unknown values -> 0), one row each."""
    c = model.config
    lab = encode_labels([dict(t) for t in traces], model.vocab, c.n_points, c.coord_size, c.coord_bins)
    return {k: torch.from_numpy(v) for k, v in lab.items()}


def _ratio(logits: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    lp = F.log_softmax(logits, -1)
    return (lp.gather(-1, index.unsqueeze(-1)).squeeze(-1) - lp.max(-1).values).clamp(min=FLOOR)


@torch.no_grad()
def log_ratios(model: ReasoningVLA, h: torch.Tensor, r: Mapping[str, torch.Tensor],
               fields: Sequence[str] = FIELDS) -> dict[str, torch.Tensor]:
    """Per trace (row of `h` and `r`) and field in `fields`: the mean over the field's tokens of
    log p(the trace's value) - log max p, given the trace's fields before it (<= 0).

    Boxes are judged on the objects the trace places (its `box_present`); a trace with no box
    scores 0 there (nothing to judge).
    """
    unknown = set(fields) - set(FIELDS)
    if unknown:
        raise ValueError(f"unknown trace fields {sorted(unknown)}; allowed: {', '.join(FIELDS)}")
    out: dict[str, torch.Tensor] = {}
    for f in fields:
        if f in REASONING_FIELDS:
            out[f] = _ratio(model.head(f, h, dict(r)), r[f])
        elif f == "points":
            out[f] = _ratio(model.head("points", h, dict(r)), r["points"]).mean(1)
        else:
            box = model.head("boxes", h, dict(r))
            coords = box[..., 1:].reshape(*box.shape[:2], 4, -1)  # (B, objects, 4, bins)
            per_object = _ratio(coords, r["boxes"]).mean(-1)
            present = r["box_present"].float()
            out[f] = (per_object * present).sum(1) / present.sum(1).clamp(min=1.0)
    return out


def consistency(model: ReasoningVLA, obs: Observation, instruction: str, traces: Sequence[Mapping[str, Any]],
                fields: Sequence[str] = FIELDS, features: torch.Tensor | None = None) -> np.ndarray:
    """exp(mean over `fields` of each trace's log ratio): 1 for the model's own most likely trace
    (given its plan), smaller the less likely its fields; shape (len(traces),). `features`: the
    observation's `observation_features`, when already computed."""
    if not traces:
        return np.zeros(0)
    h = (observation_features(model, obs, instruction) if features is None else features).expand(len(traces), -1)
    ratios = log_ratios(model, h, trace_indices(model, traces), fields)
    mean = torch.stack([ratios[f] for f in fields], 1).mean(1)
    return torch.exp(mean).double().numpy()


@torch.no_grad()
def action_scores(model: ReasoningVLA, obs: Observation, instruction: str, trace: Mapping[str, Any] | None,
                  actions: np.ndarray, mode: str = "likelihood", features: torch.Tensor | None = None) -> np.ndarray:
    """One raw score per row of `actions` (n, D) under the trace (None: the model's own most likely
    trace): `likelihood`, the mean over dimensions of the log-probability of the action's bin;
    `distance`, minus the mean squared distance to the expected action. Higher is better.
    `features`: the observation's `observation_features`, when already computed."""
    if mode not in ("likelihood", "distance"):
        raise ValueError(f"mode must be 'likelihood' or 'distance', got {mode!r}")
    h = observation_features(model, obs, instruction) if features is None else features
    if trace is None:
        r = model.sample_reasoning(h, 0.0, torch.Generator().manual_seed(0))
    else:
        r = trace_indices(model, [trace])
    logits = model.action_logits(h, r)[0]  # (D, bins)
    a = torch.as_tensor(np.asarray(actions, dtype=np.float32)).reshape(len(actions), -1)[:, : logits.shape[0]]
    if mode == "distance":
        return (-((a - model.expected_action(logits)[None]) ** 2).mean(1)).double().numpy()
    lp = F.log_softmax(logits, -1)  # (D, bins)
    bins = model.actions_to_bins(a)  # (n, D)
    return lp.gather(1, bins.T).T.mean(1).double().numpy()
