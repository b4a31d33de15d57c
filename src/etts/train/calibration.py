"""Calibrating the action verifier's Ŝ_a on held-out preference data.

    etts train calibrate-action-verifier --model etts:weights/action_verifier --data held_out.npz

The verifier scores every policy sample of the data (`sources == 0`; all candidates when the
file has no sources). A share of the episodes (`--fit-fraction`) fits Ŝ_a = σ(a·S_a + b), the
rest reports how calibrated it is, and `calibration.json` is written next to the weights (or to
`--out`), where `action_verifier: {type: reward_model}` finds it for `normalizer: calibrated`.

Two fits:

* `temperature` (default): a from the pairwise Bradley-Terry likelihood of the data's (winner,
  loser) pairs, P(w ≻ l) = σ(a·(S_w − S_l)); b puts the median policy sample at 0.5, so Ŝ_a =
  P(the action beats a typical policy sample), calibrated on the pairs. This is what a verifier
  trained on preferences can say; absolute "good action" labels need scores comparable across
  states, which a pairwise loss does not ask for.
* `platt`: a logistic regression of "this action is good" on S_a, where good means a
  normalised RMSE to the expert at most the `--label-quantile` of the fit split's policy-sample
  errors (the median by default).

A scale a < 0 (a verifier worse than chance on this data) is clipped to 0: Ŝ_a is then a
constant and S = S_c·Ŝ_a ranks by S_c alone.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from etts.calibration import CALIBRATION_FILE, Calibration, sigmoid
from etts.config import knob
from etts.train.command import parse_command, save_config


def fit_platt(scores: np.ndarray, labels: np.ndarray, ridge: float = 1e-6, iters: int = 100) -> tuple[float, float]:
    """Logistic regression P(label | s) = σ(a·s + b) by Newton's method; returns (a, b)."""
    x = np.asarray(scores, np.float64)
    y = np.asarray(labels, np.float64)
    if x.size == 0:
        raise ValueError("no scores to calibrate on")
    design = np.stack([x, np.ones_like(x)], axis=1)
    w = np.array([0.0, np.log((y.mean() + 1e-6) / (1 - y.mean() + 1e-6))])
    for _ in range(iters):
        p = sigmoid(design @ w)
        grad = design.T @ (p - y) + ridge * w
        hess = design.T @ (design * (p * (1 - p))[:, None]) + ridge * np.eye(2)
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.abs(step).max() < 1e-10:
            break
    return float(w[0]), float(w[1])


def fit_temperature(diffs: np.ndarray, iters: int = 100) -> float:
    """The scale a maximising Σ log σ(a·d) over winner-minus-loser score gaps d (a ≥ 0)."""
    d = np.asarray(diffs, np.float64)
    if d.size == 0:
        raise ValueError("no pairs to calibrate on")
    a = 1.0 / max(float(np.abs(d).mean()), 1e-6)
    for _ in range(iters):
        p = sigmoid(a * d)
        grad = float(((1 - p) * d).sum())
        hess = -float((p * (1 - p) * d * d).sum()) - 1e-9
        a_new = max(a - grad / hess, 0.0)
        if abs(a_new - a) < 1e-10 * max(1.0, a):
            a = a_new
            break
        a = a_new
    return a


def calibration_metrics(prob: np.ndarray, labels: np.ndarray, bins: int = 10) -> dict[str, float]:
    """Negative log-likelihood, Brier score and expected calibration error (equal-width bins)."""
    p = np.clip(np.asarray(prob, np.float64), 1e-12, 1 - 1e-12)
    y = np.asarray(labels, np.float64)
    idx = np.minimum((p * bins).astype(int), bins - 1)
    ece = sum(abs(p[idx == k].mean() - y[idx == k].mean()) * (idx == k).mean() for k in range(bins) if (idx == k).any())
    return {"nll": float(-(y * np.log(p) + (1 - y) * np.log(1 - p)).mean()), "brier": float(((p - y) ** 2).mean()),
            "ece": float(ece), "n": int(y.size), "positives": float(y.mean())}


def fit_calibration(scores: np.ndarray, errors: np.ndarray, policy: np.ndarray, pairs: np.ndarray,
                    fit: np.ndarray, method: str = "temperature", label_quantile: float = 0.5) -> Calibration:
    """Fits on samples `fit` and reports on the others.

    Args:
        scores: (S, K) raw verifier scores.
        errors: (S, K) normalised RMSE of each candidate to the expert.
        policy: (S, K) bool, the candidates that are policy samples (what Ŝ_a is applied to).
        pairs: (P, 3) rows (sample, winner, loser).
        fit: (S,) bool, the samples the fit uses; the rest is held out for the metrics.
        method: `temperature` or `platt`.
        label_quantile: the "good action" error threshold, as a quantile of the fit split's
            policy-sample errors.
    """
    if method not in ("platt", "temperature"):
        raise ValueError(f"method must be 'platt' or 'temperature', got {method!r}")
    if not fit.any() or fit.all():
        raise ValueError("the fit split and the held-out split must both be non-empty")
    tau = float(np.quantile(errors[fit][policy[fit]], label_quantile))
    good = errors <= tau
    diffs = scores[pairs[:, 0], pairs[:, 1]] - scores[pairs[:, 0], pairs[:, 2]]
    pair_fit = fit[pairs[:, 0]]
    if method == "platt":
        a, b = fit_platt(scores[fit][policy[fit]], good[fit][policy[fit]])
        if a < 0:
            a, b = 0.0, float(np.log(good[fit][policy[fit]].mean() / (1 - good[fit][policy[fit]].mean())))
    else:
        a = fit_temperature(diffs[pair_fit])
        b = -a * float(np.median(scores[fit][policy[fit]]))
    cal = Calibration(a, b, method)
    held = ~fit
    pair_held = ~pair_fit
    prob_pairs = sigmoid(a * diffs[pair_held])
    info: dict[str, Any] = {
        "label_error_threshold": tau, "label_quantile": label_quantile,
        "fit_samples": int(fit.sum()), "held_out_samples": int(held.sum()),
        "held_out_labels": calibration_metrics(cal(scores[held][policy[held]]), good[held][policy[held]]),
        "held_out_labels_sigmoid": calibration_metrics(sigmoid(scores[held][policy[held]]), good[held][policy[held]]),
        "held_out_pair_accuracy": float(np.mean((np.sign(diffs[pair_held]) + 1) / 2)),
        "held_out_pair_nll": float(-np.log(np.clip(prob_pairs, 1e-12, 1)).mean()),
        "raw_score_quantiles": {q: float(np.quantile(scores[policy], float(q))) for q in ("0.05", "0.5", "0.95")},
    }
    return Calibration(a, b, method, info)


def score_all(net: Any, data: Any) -> np.ndarray:
    """(S, K) raw scores of every candidate, one batched call per observation."""
    return np.stack([np.asarray(net.score(data.images[s], str(data.instructions[s]), data.candidates[s]), np.float64)
                     for s in range(len(data.images))])


@dataclass
class CalibrationConfig:
    """`etts train calibrate-action-verifier` (flags, `--config FILE.yaml` or `--set`; saved as
    `calibration_config.yaml` next to the calibration it writes)."""

    model: str = knob("etts:weights/action_verifier", doc="action-verifier folder")
    data: list[str] = field(default_factory=list, metadata={"doc": "preference .npz file(s) the verifier was not trained on"})
    method: Literal["platt", "temperature"] = "temperature"
    label_quantile: float = knob(0.5, gt=0, lt=1, doc="platt: good = error at most this quantile")
    fit_fraction: float = knob(0.7, gt=0, lt=1, doc="episodes used to fit; the rest reports")
    seed: int = 0
    out: str = knob("", doc=f"where to write (default: MODEL/{CALIBRATION_FILE})")


def main(argv: list[str]) -> int:
    """`etts train calibrate-action-verifier`."""
    args = parse_command("etts train calibrate-action-verifier",
                         "fit the action verifier's Ŝ_a calibration on held-out preference data", CalibrationConfig, argv,
                         required=("data",))
    from etts.data.pairs import PreferenceData
    from etts.verifiers.reward_net import RewardNet
    from etts.weights import resolve

    data = PreferenceData.concat([PreferenceData.load(d) for d in args.data])
    net = RewardNet.load(resolve(args.model))
    scores = score_all(net, data)
    policy = np.ones(data.errors.shape, bool) if data.sources is None else np.asarray(data.sources) == 0
    held = data.held_out_samples(1.0 - args.fit_fraction, np.random.default_rng(args.seed))
    fit = ~np.isin(np.arange(len(data.images)), held)
    cal = fit_calibration(scores, data.errors, policy, data.pairs, fit, args.method, args.label_quantile)
    command = ["etts", "train", "calibrate-action-verifier", "--model", args.model, "--data",
               *[Path(d).name for d in args.data], "--method", args.method, "--label-quantile", str(args.label_quantile),
               "--fit-fraction", str(args.fit_fraction), "--seed", str(args.seed)]
    cal.info.update(data=[Path(d).name for d in args.data], command=" ".join(command))
    path = cal.save(Path(args.out) if args.out else Path(resolve(args.model)))
    save_config(args, path.parent, path.stem + "_config.yaml")
    print(json.dumps({"out": str(path), "scale": cal.scale, "bias": cal.bias, **cal.info}))
    return 0
