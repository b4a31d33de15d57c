"""Per-arm metrics computed from the results store (never re-derived from logs)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95% by default)."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass
class ArmSummary:
    arm: str
    episodes: int
    successes: int
    errors: int
    success_rate: float
    ci: tuple[float, float]
    mean_steps: float
    decision_latency_mean: float
    decision_latency_p50: float
    decision_latency_p95: float
    samples_per_decision: float
    engine_overhead_ms: float

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def summarize(arm: str, episodes: list[dict[str, Any]], decisions: list[dict[str, Any]]) -> ArmSummary:
    """Aggregates one arm's episode rows and decision-step records."""
    ok = [e for e in episodes if e["status"] == "ok"]
    succ = sum(int(e["success"]) for e in ok)
    lat = np.array([d["timings"].get("total", 0.0) for d in decisions]) if decisions else np.zeros(0)
    eng = np.array([d["timings"].get("engine", 0.0) for d in decisions]) if decisions else np.zeros(0)
    samples = [d["calls"].get("action_samples", 0) for d in decisions]
    return ArmSummary(
        arm=arm,
        episodes=len(ok),
        successes=succ,
        errors=len(episodes) - len(ok),
        success_rate=succ / len(ok) if ok else float("nan"),
        ci=wilson_interval(succ, len(ok)),
        mean_steps=float(np.mean([e["steps"] for e in ok])) if ok else float("nan"),
        decision_latency_mean=float(lat.mean()) if lat.size else 0.0,
        decision_latency_p50=float(np.percentile(lat, 50)) if lat.size else 0.0,
        decision_latency_p95=float(np.percentile(lat, 95)) if lat.size else 0.0,
        samples_per_decision=float(np.mean(samples)) if samples else 0.0,
        engine_overhead_ms=float(eng.mean() * 1e3) if eng.size else 0.0,
    )


def summarize_store(store: Any, arms: list[str]) -> list[ArmSummary]:
    eps = store.episodes()
    out = []
    for arm in arms:
        rows = [e for e in eps if e["arm"] == arm]
        out.append(summarize(arm, rows, store.decision_rows(arm)))
    return out


def format_table(summaries: list[ArmSummary]) -> str:
    """A Markdown table: arm, SR with 95% CI, steps, decision latency, samples per decision."""
    head = "| arm | success | SR | 95% CI | mean steps | decision ms (mean / p95) | samples/decision | errors |"
    lines = [head, "|---|---|---|---|---|---|---|---|"]
    for s in summaries:
        lines.append(
            f"| {s.arm} | {s.successes}/{s.episodes} | {100 * s.success_rate:.1f}% | "
            f"[{100 * s.ci[0]:.1f}, {100 * s.ci[1]:.1f}] | {s.mean_steps:.1f} | "
            f"{1e3 * s.decision_latency_mean:.2f} / {1e3 * s.decision_latency_p95:.2f} | "
            f"{s.samples_per_decision:.1f} | {s.errors} |"
        )
    return "\n".join(lines)


def dump_summaries(summaries: list[ArmSummary]) -> str:
    return json.dumps([s.as_dict() for s in summaries], indent=2)
