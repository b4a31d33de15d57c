"""Examples for the small reasoning verifier and feedback advisor, built from labelled demos.

Each example is one E-CoT trace at one demo step, with the step's observation (images only: no
privileged state reaches a model) and the previous executed pairs (label reasoning + expert
action) as history. Positives are the step's label and embedded-policy samples that agree with
it on subtask and move; negatives are corrupted labels (`CORRUPTIONS`) and policy samples that
disagree. Prompts are built by the verifier's and advisor's own prompt builders, so training
and inference inputs are identical.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from etts.data.steps import Steps, episode_start
from etts.data.steps import step_observation as observation
from etts.models.critique import same_plan
from etts.reasoning.ecot import ECOT
from etts.types import HistoryEntry, JointPair, Prompt, Reasoning

Fields = dict[str, Any]


@dataclass
class Example:
    """One trace to judge.

    Attributes:
        index: step index in the `Steps` it came from.
        reasoning: the trace.
        label: 1 when the trace is sound, 0 otherwise.
        kind: `label`, `policy_pos`, a corruption name, or `policy` (a disagreeing sample).
    """

    index: int
    reasoning: Reasoning
    label: int
    kind: str


def to_reasoning(fields: Mapping[str, Any]) -> Reasoning:
    """E-CoT fields -> `Reasoning`, through the format's text (as the embedded policy does)."""
    return ECOT.parse(ECOT.format(fields))


def history(steps: Steps, i: int, k: int) -> list[HistoryEntry]:
    """The last `k` executed pairs before step `i` in its episode (label reasoning, expert action)."""
    start = max(episode_start(steps, i), i - k)
    out = []
    for j in range(start, i):
        pair = JointPair(to_reasoning(steps.labels[j]), steps.actions[j], batch=0, index=0)
        out.append(HistoryEntry(pair=pair, observation=observation(steps, j), step=j - episode_start(steps, j)))
    return out


# ----------------------------------------------------------------------------------- corruptions


def _move_reasoning(fields: Fields) -> str:
    # The labels' (and the policy's) phrasing; a corrupted subtask or move is restated consistently.
    if fields["move"] == "stop":
        return str(fields["subtask_reasoning"])
    return f"To {fields['subtask']}, the gripper should {fields['move']}."


def _names_in(text: str, names: Sequence[str]) -> list[str]:
    return [n for n in sorted(names, key=len, reverse=True) if n in text]


def wrong_object(fields: Fields, rng: np.random.Generator, vocab: Mapping[str, Sequence[str]]) -> Fields | None:
    """The object named by the subtask (or else the plan) replaced by another visible object."""
    names = list(fields.get("boxes", {}))
    src = _names_in(str(fields.get("subtask", "")), names) or _names_in(str(fields.get("plan", "")), names)
    others = [n for n in names if not src or n != src[0]]
    if not src or not others:
        return None
    old, new = src[0], str(rng.choice([n for n in others if n not in src[0] and src[0] not in n] or others))
    return _rename(fields, old, new)


def _rename(fields: Fields, old: str, new: str) -> dict[str, Any]:
    """`fields` with object `old` renamed `new` in the plan, the subtask and both reasonings."""
    out = dict(fields)
    for key in ("plan", "subtask_reasoning", "subtask", "move_reasoning"):
        out[key] = str(fields.get(key, "")).replace(old, new)
    return out


def wrong_task(fields: Fields, rng: np.random.Generator, vocab: Mapping[str, Sequence[str]]) -> Fields | None:
    """A sound trace for another task in the same scene: the plan's object (the one the instruction
    names) replaced by another visible object throughout, and while the subtask heads for it the
    gripper path moves with it. Only the instruction says it is wrong — in closed loop this is how
    the policy fails (it heads for the wrong object with a self-consistent trace), which
    `wrong_object` (text replaced, path still at the right object) does not teach."""
    boxes = fields.get("boxes", {})
    names = list(boxes)
    task = str(fields.get("task", ""))
    plan = str(fields.get("plan", ""))
    src = sorted((n for n in _names_in(plan, names) if n in task), key=plan.find)  # the first one it moves to
    if not src:
        return None
    old = src[0]
    others = [n for n in names if n not in task and old not in n and n not in old]
    if not others:
        return None
    new = str(rng.choice(others))
    out = _rename(fields, old, new)
    pts = np.asarray(fields.get("points", []), dtype=np.float64)
    if old in str(fields.get("subtask", "")) and old in boxes and new in boxes and pts.ndim == 2 and len(pts):
        shift = np.subtract(boxes[new], boxes[old]).reshape(2, 2).mean(0)  # box centre to box centre
        out["points"] = np.clip(np.round(pts + shift), 0, 255).astype(int).tolist()
    return out


def shift_boxes(fields: Fields, rng: np.random.Generator, vocab: Mapping[str, Sequence[str]]) -> Fields | None:
    """One or two boxes (the subtask's object first) moved 24-64 px in a random direction."""
    boxes = {n: list(b) for n, b in fields.get("boxes", {}).items()}
    if not boxes:
        return None
    target = _names_in(str(fields.get("subtask", "")), list(boxes)) or [str(rng.choice(list(boxes)))]
    picks = {target[0], str(rng.choice(list(boxes)))}
    for n in picks:
        d = rng.uniform(24, 64) * np.exp(1j * rng.uniform(0, 2 * np.pi))
        dx, dy = round(d.real), round(d.imag)
        x0, y0, x1, y1 = boxes[n]
        dx = int(np.clip(dx, -x0, 255 - x1))
        dy = int(np.clip(dy, -y0, 255 - y1))
        boxes[n] = [x0 + dx, y0 + dy, x1 + dx, y1 + dy]
    if all(boxes[n] == list(fields["boxes"][n]) for n in picks):
        return None
    return {**fields, "boxes": boxes}


def swap_boxes(fields: Fields, rng: np.random.Generator, vocab: Mapping[str, Sequence[str]]) -> Fields | None:
    """The boxes of the subtask's object and another object exchanged."""
    boxes = dict(fields.get("boxes", {}))
    if len(boxes) < 2:
        return None
    a = (_names_in(str(fields.get("subtask", "")), list(boxes)) or [str(rng.choice(list(boxes)))])[0]
    far = [n for n in boxes if n != a and abs(boxes[n][0] - boxes[a][0]) + abs(boxes[n][1] - boxes[a][1]) > 24]
    if not far:
        return None
    b = str(rng.choice(far))
    boxes[a], boxes[b] = boxes[b], boxes[a]
    return {**fields, "boxes": boxes}


def wrong_subtask(fields: Fields, rng: np.random.Generator, vocab: Mapping[str, Sequence[str]]) -> Fields | None:
    """Another subtask of the task's plan (move reasoning restated with it)."""
    choices = [s for s in [*str(fields.get("plan", "")).split(", "), "done"] if s and s != fields.get("subtask")]
    if not choices:
        return None
    out = {**fields, "subtask": str(rng.choice(choices))}
    return {**out, "move_reasoning": _move_reasoning(out)}


def wrong_move(fields: Fields, rng: np.random.Generator, vocab: Mapping[str, Sequence[str]]) -> Fields | None:
    """Another primitive move (move reasoning restated with it)."""
    choices = [m for m in vocab.get("move", ()) if m != fields.get("move")]
    if not choices:
        return None
    out = {**fields, "move": str(rng.choice(choices))}
    return {**out, "move_reasoning": _move_reasoning(out)}


def move_points(fields: Fields, rng: np.random.Generator, vocab: Mapping[str, Sequence[str]]) -> Fields | None:
    """The gripper positions displaced: the path reversed and/or offset by 20-60 px."""
    pts = np.asarray(fields.get("points", []), dtype=np.float64)
    if pts.ndim != 2 or len(pts) < 2:
        return None
    d = rng.uniform(20, 60) * np.exp(1j * rng.uniform(0, 2 * np.pi))
    offset = np.array([d.real, d.imag])
    new = pts + offset
    if rng.random() < 0.5:  # the path heads the other way from the first point
        new = pts[0] - (pts - pts[0]) * rng.uniform(2, 4) + offset * rng.uniform(0, 1)
    new = np.clip(np.round(new), 0, 255).astype(int)
    if np.abs(new - pts).max() < 12:
        return None
    return {**fields, "points": new.tolist()}


def wrong_plan(fields: Fields, rng: np.random.Generator, vocab: Mapping[str, Sequence[str]]) -> Fields | None:
    """The plan of another task of the scene that has the current subtask too (the bowl to the
    plate where the instruction asks for the stove, while both move to the bowl): a sound trace for
    the wrong goal. What a policy given a rewritten instruction it cannot read samples."""
    plan, sub = str(fields.get("plan", "")), str(fields.get("subtask", ""))
    choices = [p for p in vocab.get("plan", ()) if p != plan and sub in p.split(", ")]
    if not plan or not choices:
        return None
    return {**fields, "plan": str(rng.choice(choices))}


Corruption = Callable[[Fields, np.random.Generator, Mapping[str, Sequence[str]]], "Fields | None"]
CORRUPTIONS: dict[str, Corruption] = {
    "wrong_object": wrong_object,
    "wrong_task": wrong_task,
    "shift_boxes": shift_boxes,
    "swap_boxes": swap_boxes,
    "wrong_subtask": wrong_subtask,
    "wrong_move": wrong_move,
    "move_points": move_points,
}


def field_vocab(steps: Steps) -> dict[str, list[str]]:
    """The label values of the text fields seen in `steps` (corruptions draw from them)."""
    out: dict[str, list[str]] = {}
    for key in ("subtask", "move", "subtask_reasoning"):
        out[key] = sorted({str(lab[key]) for lab in steps.labels})
    out["plan"] = sorted({str(lab["plan"]) for lab in steps.labels if lab.get("plan")})
    return out


def agrees(sample: Mapping[str, Any], label: Mapping[str, Any], plan: bool = False) -> bool:
    """True when a sampled trace has the label's subtask and move (and, with `plan`, its plan)."""
    same = sample.get("subtask") == label.get("subtask") and sample.get("move") == label.get("move")
    if plan and label.get("plan"):
        same = same and same_plan(sample.get("plan"), label["plan"])
    return same


# -------------------------------------------------------------------------------------- examples


def policy_samples(policy: Any, steps: Steps, i: int, n: int, rng: np.random.Generator) -> list[Reasoning]:
    """`n` traces of the embedded policy at step `i` (distinct texts)."""
    obs = observation(steps, i)
    seen: dict[str, Reasoning] = {}
    for r in policy.sample_reasoning(obs, Prompt(steps.instructions[i]), n, rng):
        seen.setdefault(r.text, r)
    return list(seen.values())


def step_examples(
    steps: Steps,
    i: int,
    rng: np.random.Generator,
    vocab: Mapping[str, Sequence[str]],
    policy: Any = None,
    n_policy: int = 8,
    n_corrupt: int = 2,
    plan: bool = False,
) -> list[Example]:
    """Examples at step `i`: the label, an agreeing and up to two disagreeing policy samples, and
    `n_corrupt` corruptions of distinct kinds. With `plan`, a sample agrees only with the label's
    plan too, and `wrong_plan` joins the corruptions (tasks of one scene that share subtasks)."""
    lab = dict(steps.labels[i])
    out = [Example(i, to_reasoning(lab), 1, "label")]
    if policy is not None and n_policy:
        pos: list[Reasoning] = []
        neg: list[Reasoning] = []
        for r in policy_samples(policy, steps, i, n_policy, rng):
            (pos if agrees(r.fields, lab, plan) else neg).append(r)
        out += [Example(i, r, 1, "policy_pos") for r in pos[:1]]
        out += [Example(i, r, 0, "policy") for r in neg[:2]]
    kinds = {**CORRUPTIONS, "wrong_plan": wrong_plan} if plan else CORRUPTIONS
    for kind in rng.permutation(list(kinds)):
        if sum(e.kind in kinds for e in out) >= n_corrupt:
            break
        bad = kinds[str(kind)](lab, rng, vocab)
        if bad is not None:
            out.append(Example(i, to_reasoning(bad), 0, str(kind)))
    return out


def build_examples(
    steps: Steps,
    indices: Sequence[int] | np.ndarray,
    rng: np.random.Generator,
    policy: Any = None,
    n_policy: int = 8,
    n_corrupt: int = 2,
    log_every: int = 0,
    plan: bool = False,
) -> list[Example]:
    """`step_examples` at each of `indices`."""
    vocab = field_vocab(steps)
    out: list[Example] = []
    for k, i in enumerate(indices):
        out += step_examples(steps, int(i), rng, vocab, policy, n_policy, n_corrupt, plan)
        if log_every and (k + 1) % log_every == 0:
            print(json.dumps({"examples_at_step": k + 1, "of": len(indices), "examples": len(out)}), flush=True)
    return out


def save_examples(examples: Sequence[Example], path: str | Path) -> None:
    """One JSON line per example (the trace as text; it is parsed back on load)."""
    with open(path, "w") as f:
        for e in examples:
            f.write(json.dumps({"index": e.index, "text": e.reasoning.text, "label": e.label, "kind": e.kind}) + "\n")


def load_examples(path: str | Path) -> list[Example]:
    """Inverse of `save_examples`."""
    out = []
    for line in Path(path).read_text().splitlines():
        d = json.loads(line)
        out.append(Example(int(d["index"]), ECOT.parse(d["text"]), int(d["label"]), str(d["kind"])))
    return out


# ------------------------------------------------------------------------------- steps cache


def load_steps_cached(demos: str, cache: str | Path | None, image_size: int = 128) -> Steps:
    """`load_steps(demos)` (a directory or file, or several comma-separated), kept as an `.npz` at
    `cache` (reading the HDF5 demos takes minutes)."""
    from etts.data.steps import load_steps

    if cache is not None and Path(cache).is_file():
        with np.load(cache, allow_pickle=False) as z:
            return Steps(
                agentview=z["agentview"], wrist=z["wrist"], state=z["state"], actions=z["actions"],
                instructions=[str(s) for s in z["instructions"]], labels=[json.loads(str(s)) for s in z["labels"]],
                episode=z["episode"], meta={"cache": str(cache)},
            )
    s = load_steps([d for d in demos.split(",") if d], image_size=image_size)
    if cache is not None:
        save_steps_cache(s, cache)
    return s


def save_steps_cache(s: Steps, cache: str | Path) -> Path:
    """Writes `s` as the `.npz` that `load_steps_cached` reads back."""
    Path(cache).parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        cache, agentview=s.agentview, wrist=s.wrist, state=s.state, actions=s.actions, episode=s.episode,
        instructions=np.array(s.instructions), labels=np.array([json.dumps(lab) for lab in s.labels]),
    )
    return Path(cache)


def sample_indices(steps: Steps, stride: int, rng: np.random.Generator) -> np.ndarray:
    """Every `stride`-th step (random phase per episode)."""
    out = []
    for e in np.unique(steps.episode):
        idx = np.flatnonzero(steps.episode == e)
        out.append(idx[int(rng.integers(stride)) :: stride])
    return np.concatenate(out) if out else np.zeros(0, int)
