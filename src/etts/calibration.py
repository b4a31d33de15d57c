"""The action verifier's fitted score calibration: Ŝ_a = σ(a·S_a + b), saved as `calibration.json`.

Fitted by `etts train calibrate-action-verifier`, saved next to the action verifier's weights
and read by it (`verifiers.reward_model`); the engine's `calibrated` normaliser applies it
(`engine.scoring`). It lives below both, so neither imports the other.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

CALIBRATION_FILE = "calibration.json"


@dataclass(frozen=True)
class Calibration:
    """Ŝ_a = σ(scale · S_a + bias), fitted on held-out data.

    Attributes:
        scale: a (1 / temperature).
        bias: b.
        method: `temperature` (a from the pairwise Bradley-Terry likelihood, b so that the median
            policy sample maps to 0.5) or `platt` (logistic fit to "this action is good" labels).
        info: how it was fitted (data, label threshold, held-out metrics, the command).
    """

    scale: float
    bias: float
    method: str = "temperature"
    info: dict[str, Any] = field(default_factory=dict)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return sigmoid(self.scale * np.asarray(x, dtype=np.float64) + self.bias)

    def save(self, folder: str | Path) -> Path:
        """Writes `folder/calibration.json`; returns its path."""
        path = Path(folder) / CALIBRATION_FILE if Path(folder).suffix != ".json" else Path(folder)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(asdict(self), indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Reads a `calibration.json` (or the one in folder `path`)."""
        p = Path(path)
        p = p / CALIBRATION_FILE if p.is_dir() else p
        d = json.loads(p.read_text())
        return cls(float(d["scale"]), float(d["bias"]), str(d.get("method", "temperature")), dict(d.get("info", {})))

    @classmethod
    def find(cls, folder: str | Path) -> Calibration | None:
        """The calibration saved in `folder`, or None."""
        p = Path(folder) / CALIBRATION_FILE
        return cls.load(p) if p.is_file() else None


def sigmoid(x: np.ndarray) -> np.ndarray:
    """Element-wise logistic function (numerically stable); independent of the batch."""
    x = np.asarray(x, dtype=np.float64)
    out = np.empty_like(x)
    pos = x >= 0
    out[pos] = 1.0 / (1.0 + np.exp(-x[pos]))
    ex = np.exp(x[~pos])
    out[~pos] = ex / (1.0 + ex)
    return out
