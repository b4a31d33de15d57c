"""Which plan does an instruction ask for? A linear text classifier over the plans of a task suite.

The embedded judges are tiny VLMs trained from scratch: they read a rewritten instruction ("Position
the dish on the cooktop") against a trace's plan far worse than the words allow
(`benchmarks/rewrite_knowledge.py`). A 7B judge brings that language knowledge zero-shot; on a CPU
it comes from this model: multinomial logistic regression over an instruction's words and the
character 4-grams of its words, one class per plan the demonstrations know, trained on the
canonical instructions and the paraphrases a judge may learn from
(`etts train plan-grounding`). It sees text only, never the scene or a privileged state.

    >>> g = fit(["put the bowl on the plate", "turn on the stove"], ["bowl to plate", "stove on"])
    >>> g.best("place the bowl onto the plate")[0]
    'bowl to plate'

Pure numpy; saved as one JSON file (`save` / `load`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from etts.models.critique import same_plan

FILE = "plan_grounding.json"


def featurize(text: str) -> list[str]:
    """The features of `text`: its lower-case words and the character 4-grams of each word
    (with word boundaries), so that "cooktop" and "cook" share some."""
    words = re.findall(r"[a-z]+", text.lower())
    out = [f"w:{w}" for w in words]
    for w in words:
        b = f"<{w}>"
        out += [f"c:{b[i:i + 4]}" for i in range(len(b) - 3)]
    return out


class Grounding(Protocol):
    """What a plan judge offers (the trained `PlanGrounding`, the zero-shot `SentenceGrounding`)."""

    plans: list[str]
    instructions: list[str]

    def probs(self, instruction: str) -> np.ndarray: ...

    def prob_of(self, instruction: str, plan: str) -> float | None: ...

    def best(self, instruction: str) -> tuple[str, float]: ...

    def canonical(self, instruction: str) -> tuple[str, float]: ...

    def grounded(self, instruction: str, min_confidence: float = 0.0) -> str: ...


class PlanChoice:
    """What a plan judge derives from its `probs`: the probability of a plan, the most likely plan,
    its canonical instruction, the grounded instruction (shared by the trained and the zero-shot judge)."""

    plans: list[str]
    instructions: list[str]

    _probs: dict[str, np.ndarray]

    def logits(self, instruction: str) -> np.ndarray:  # pragma: no cover - abstract
        """(C,) unnormalised log-probabilities of the plans for `instruction`."""
        raise NotImplementedError

    def probs(self, instruction: str) -> np.ndarray:
        """(C,) P(plan | instruction), the softmax of `logits`, in the order of `plans` (kept per
        instruction: an episode asks about the same one at every step; the array is read-only)."""
        p = self._probs.get(instruction)
        if p is None:
            z = self.logits(instruction)
            e = np.exp(z - z.max())
            p = e / e.sum()
            p.flags.writeable = False
            self._probs[instruction] = p
        return p

    def prob_of(self, instruction: str, plan: str) -> float | None:
        """P(`plan` | instruction) (plans compared by `same_plan`); None for a plan not among `plans`."""
        for k, p in enumerate(self.plans):
            if same_plan(plan, p):
                return float(self.probs(instruction)[k])
        return None

    def best(self, instruction: str) -> tuple[str, float]:
        """The most likely plan for `instruction` and its probability."""
        p = self.probs(instruction)
        k = int(np.argmax(p))
        return self.plans[k], float(p[k])

    def canonical(self, instruction: str) -> tuple[str, float]:
        """The canonical instruction of the most likely plan for `instruction`, and the plan's
        probability ("" when the model was fitted without instructions)."""
        plan, p = self.best(instruction)
        k = self.plans.index(plan)
        return (self.instructions[k] if k < len(self.instructions) else ""), p

    def grounded(self, instruction: str, min_confidence: float = 0.0) -> str:
        """`canonical(instruction)`'s text when the plan's probability is at least
        `min_confidence`, else `instruction` itself (also when no canonical instruction is known)."""
        text, p = self.canonical(instruction)
        return text if text and p >= min_confidence else instruction


@dataclass
class PlanGrounding(PlanChoice):
    """P(plan | instruction) over `plans`.

    Attributes:
        plans: the class plans (the demonstrations' plan texts).
        features: feature -> row of `weights`.
        weights: (F, C) float weights; `bias`: (C,).
        instructions: the canonical instruction of each plan ("" where unknown), for
            `canonical`.
    """

    plans: list[str]
    features: dict[str, int]
    weights: np.ndarray
    bias: np.ndarray
    instructions: list[str] = field(default_factory=list)
    _probs: dict[str, np.ndarray] = field(default_factory=dict, init=False, repr=False, compare=False)

    def vector(self, text: str) -> np.ndarray:
        """The L2-normalised binary feature vector of `text` (features the model lacks are dropped)."""
        v = np.zeros(len(self.features))
        for f in featurize(text):
            k = self.features.get(f)
            if k is not None:
                v[k] = 1.0
        n = float(np.linalg.norm(v))
        return v / n if n else v

    def logits(self, instruction: str) -> np.ndarray:
        """(C,) the classifier's scores of the plans for `instruction`."""
        return np.asarray(self.vector(instruction) @ self.weights + self.bias)

    def save(self, folder: str | Path) -> Path:
        """Writes `folder/plan_grounding.json`; returns its path."""
        path = Path(folder) / FILE
        path.parent.mkdir(parents=True, exist_ok=True)
        names = sorted(self.features, key=self.features.__getitem__)
        path.write_text(json.dumps({
            "plans": self.plans, "instructions": self.instructions, "features": names,
            "weights": np.round(self.weights, 5).tolist(), "bias": np.round(self.bias, 5).tolist(),
        }))
        return path

    @classmethod
    def load(cls, path: str | Path) -> Grounding:
        """A model saved by `save` (a folder or the JSON file itself), or the zero-shot judge saved
        the same way (`etts.models.sentence_grounding`, `"kind": "sentence_encoder"`); ValueError
        naming the file when it is missing or not such a model."""
        p = Path(path)
        p = p / FILE if p.is_dir() else p
        try:
            d = json.loads(p.read_text())
            if isinstance(d, dict) and d.get("kind") == "sentence_encoder":
                from etts.models.sentence_grounding import SentenceGrounding

                return SentenceGrounding.from_dict(d)
            weights = np.asarray(d["weights"], dtype=np.float64).reshape(len(d["features"]), len(d["plans"]))
            return cls(list(d["plans"]), {f: k for k, f in enumerate(d["features"])}, weights,
                       np.asarray(d["bias"], dtype=np.float64), [str(x) for x in d.get("instructions", [])])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{p} is not a plan-grounding model (written by `etts train plan-grounding`): {e}") from None


def fit(texts: Sequence[str], plans: Sequence[str], l2: float = 1e-4, steps: int = 2000, lr: float = 4.0,
        instructions: Mapping[str, str] | None = None) -> PlanGrounding:
    """Multinomial logistic regression of `plans` on `texts` by full-batch gradient descent
    (deterministic: no randomness to seed).

    Args:
        texts: instructions; plans: the plan each asks for (the classes are their distinct values,
            in order of first appearance).
        l2: weight decay; steps, lr: gradient-descent steps and step size.
        instructions: plan -> its canonical instruction (kept for `PlanGrounding.canonical`).
    """
    if len(texts) != len(plans) or not texts:
        raise ValueError(f"fit needs as many plans as texts (got {len(texts)} texts, {len(plans)} plans), at least one")
    classes = list(dict.fromkeys(plans))
    features: dict[str, int] = {}
    for t in texts:
        for f in featurize(t):
            features.setdefault(f, len(features))
    model = PlanGrounding(classes, features, np.zeros((len(features), len(classes))), np.zeros(len(classes)),
                          [str((instructions or {}).get(c, "")) for c in classes])
    x = np.stack([model.vector(t) for t in texts])
    y = np.array([classes.index(p) for p in plans])
    for _ in range(steps):
        z = x @ model.weights + model.bias
        z -= z.max(axis=1, keepdims=True)
        p = np.exp(z)
        p /= p.sum(axis=1, keepdims=True)
        p[np.arange(len(y)), y] -= 1.0
        model.weights -= lr * (x.T @ p / len(y) + l2 * model.weights)
        model.bias -= lr * p.mean(axis=0)
    return model


def load_grounding(model: str, key: str) -> Grounding:
    """The plan-grounding model a config names (a folder, the JSON file or an `etts:` path);
    ValueError naming the config `key` when it is empty."""
    from etts.weights import resolve

    if not model:
        raise ValueError(f"{key} is required: a folder written by `etts train plan-grounding`")
    return PlanGrounding.load(resolve(model))
