"""Per-arm metrics computed from the results store (never re-derived from logs).

Latency: `decision_latency_*` is over verified decision steps; an arm without any (the `base`
strategy) uses all its steps instead (`latency_scope` says which). `step_latency_mean` is the mean
policy time over every control step, decision or not: the per-step cost a robot sees, and what the
relative latency increase against the baseline arm is computed on.
"""

from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from etts.eval.report.paired import Paired, compare
from etts.eval.store.reader import Run, read_run
from etts.eval.store.rows import EpisodeRow, StepStat

Z95 = 1.959963984540054
COMPONENTS = ("policy", "reasoning_verifier", "action_verifier", "feedback", "engine")
MODEL_CALLS = ("policy_calls", "reasoning_verifier_calls", "action_verifier", "feedback")


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95% by default)."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exact bounds where rounding would miss them
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return (lo, hi)


def relative_change(value: float, reference: float) -> float | None:
    """(value - reference) / reference, or None when the reference is 0 or not finite."""
    if not (math.isfinite(value) and math.isfinite(reference)) or reference == 0:
        return None
    return (value - reference) / reference


@dataclass
class ArmSummary:
    """Aggregates of one arm. Rates are fractions; latencies in seconds; component times in ms.

    `per_task` maps task -> [successes, ok episodes]; `rel_sr_gain` and `rel_latency_increase`
    are fractions relative to `baseline` (None for the baseline itself or when undefined);
    `paired` compares the arm with `baseline` episode by episode (`etts.eval.report.paired`).
    `modes` counts the verified decisions by how the executed pair was chosen (`greedy` =
    accepted above η, `explore`, `fallback`); `repeat_sr` is the success rate of each repeat
    (episodes grouped by their master seed), in seed order of first appearance. `failures`
    counts verifier failures per component (`reasoning_verifier`: traces whose S_c is a failure,
    `action_verifier`: candidates whose S_a is, `feedback`: unusable feedback), over every step.
    """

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
    group: str = "method"
    decisions: int = 0
    latency_scope: str = "decision"
    step_latency_mean: float = 0.0
    episode_wall_mean: float = 0.0
    reasoning_samples_per_decision: float = 0.0
    model_calls_per_decision: float = 0.0
    component_ms: dict[str, float] = field(default_factory=dict)
    per_task: dict[str, list[int]] = field(default_factory=dict)
    sweep: dict[str, Any] = field(default_factory=dict)
    family: str = ""
    baseline: str | None = None
    rel_sr_gain: float | None = None
    rel_latency_increase: float | None = None
    paired: Paired | None = None
    modes: dict[str, int] = field(default_factory=dict)
    repeat_sr: list[float] = field(default_factory=list)
    failures: dict[str, int] = field(default_factory=dict)

    @property
    def repeats(self) -> int:
        return len(self.repeat_sr)

    def repeat_mean_sd(self) -> tuple[float, float]:
        """Mean and sample standard deviation of the per-repeat success rates (s.d. NaN for R = 1)."""
        x = np.asarray(self.repeat_sr, dtype=float)
        if not x.size:
            return float("nan"), float("nan")
        return float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else float("nan")

    def mode_shares(self) -> dict[str, float]:
        """Share of the verified decisions per mode: accept (greedy), explore, fallback."""
        n = sum(self.modes.values())
        return {m: (self.modes.get(k, 0) / n if n else float("nan"))
                for m, k in (("accept", "greedy"), ("explore", "explore"), ("fallback", "fallback"))}

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def task_rate(self, task: str) -> float:
        s, n = self.per_task.get(task, [0, 0])
        return s / n if n else float("nan")


def _percentiles(x: np.ndarray) -> tuple[float, float, float]:
    if not x.size:
        return 0.0, 0.0, 0.0
    return float(x.mean()), float(np.percentile(x, 50)), float(np.percentile(x, 95))


def summarize(arm: str, episodes: list[EpisodeRow], steps: list[StepStat], group: str = "method") -> ArmSummary:
    """Aggregates one arm's episode rows and its step stats (`Run.step_stats`)."""
    ok = [e for e in episodes if e.ok]
    succ = sum(e.success for e in ok)
    per_task: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    for e in ok:
        per_task[e.task][0] += int(e.success)
        per_task[e.task][1] += 1
    seeds: dict[int, list[int]] = {}
    for e in ok:
        seeds.setdefault(e.seed, []).append(int(e.success))
    dec = [s for s in steps if s.is_decision]
    scope = "decision" if dec else "all steps"
    used = dec or steps
    lat = np.array([s.total_s for s in used], dtype=float)
    calls: Counter[str] = Counter()
    comp: Counter[str] = Counter()
    for st in used:
        calls.update(st.calls)
        comp.update({k: v for k, v in st.timings.items() if k in COMPONENTS})
    n = max(len(used), 1)
    mean, p50, p95 = _percentiles(lat)
    all_lat = np.array([s.total_s for s in steps], dtype=float)
    return ArmSummary(
        arm=arm,
        episodes=len(ok),
        successes=succ,
        errors=len(episodes) - len(ok),
        success_rate=succ / len(ok) if ok else float("nan"),
        ci=wilson_interval(succ, len(ok)),
        mean_steps=float(np.mean([e.steps for e in ok])) if ok else float("nan"),
        decision_latency_mean=mean,
        decision_latency_p50=p50,
        decision_latency_p95=p95,
        samples_per_decision=calls["action_samples"] / n,
        engine_overhead_ms=1e3 * comp["engine"] / n,
        group=group,
        decisions=len(dec),
        latency_scope=scope,
        step_latency_mean=float(all_lat.mean()) if all_lat.size else 0.0,
        episode_wall_mean=float(np.mean([e.wall_s for e in ok])) if ok else float("nan"),
        reasoning_samples_per_decision=calls["reasoning_samples"] / n,
        model_calls_per_decision=sum(calls[k] for k in MODEL_CALLS) / n,
        component_ms={k: 1e3 * comp[k] / n for k in COMPONENTS},
        per_task={k: list(v) for k, v in sorted(per_task.items())},
        repeat_sr=[sum(v) / len(v) for v in seeds.values()],
    )


def add_relative(summaries: list[ArmSummary], baseline: str | None) -> None:
    """Fills `rel_sr_gain` and `rel_latency_increase` against the arm named `baseline`."""
    ref = next((s for s in summaries if s.arm == baseline), None)
    for s in summaries:
        s.baseline = baseline if ref is not None else None
        if ref is None or s is ref:
            continue
        s.rel_sr_gain = relative_change(s.success_rate, ref.success_rate)
        s.rel_latency_increase = relative_change(s.step_latency_mean, ref.step_latency_mean)


def add_paired(summaries: list[ArmSummary], episodes: list[EpisodeRow]) -> None:
    """Fills `paired` of every arm but the baseline from the run's episode rows."""
    for s in summaries:
        if s.baseline is not None and s.arm != s.baseline:
            s.paired = compare(episodes, s.arm, s.baseline)


def summarize_store(run: Any, arms: list[str] | None = None, baseline: str | None = None) -> list[ArmSummary]:
    """Summaries of `arms` (default: every arm recorded, in plan order) of a `Run` (or an open
    `ResultsStore`, or a run directory).

    `baseline` defaults to the plan's baseline recorded in the store.
    """
    if not isinstance(run, Run):
        run = read_run(run)
    recorded = {a.name: a for a in run.arms()}
    eps = run.episodes()
    failures = run.failure_counts()
    names = arms if arms is not None else (list(recorded) or sorted({e.arm for e in eps}))
    out = []
    for arm in names:
        row = recorded.get(arm)
        s = summarize(arm, [e for e in eps if e.arm == arm], run.step_stats(arm), row.group if row else "method")
        s.sweep, s.family = (row.sweep, row.family) if row else ({}, arm)
        s.modes = run.mode_counts(arm)
        s.failures = failures.get(arm, {})
        out.append(s)
    add_relative(out, baseline if baseline is not None else run.plan.get("baseline"))
    add_paired(out, eps)
    return out


def failure_cell(s: ArmSummary) -> str:
    """`reasoning / action / feedback` verifier failures, or – when none was counted."""
    if not s.failures:
        return "–"
    return " / ".join(str(s.failures.get(k, 0)) for k in ("reasoning_verifier", "action_verifier", "feedback"))


def mode_cell(s: ArmSummary) -> str:
    """`accept / explore / fallback` shares in %, or – for arms without verified decisions."""
    sh = s.mode_shares()
    if not s.modes or not any(s.modes.get(k) for k in ("greedy", "explore", "fallback")):
        return "–"
    return " / ".join(f"{100 * sh[k]:.0f}" for k in ("accept", "explore", "fallback"))


def repeat_cell(s: ArmSummary) -> str:
    """`mean ± s.d. (R)` of the per-repeat SR in %."""
    mean, sd = s.repeat_mean_sd()
    if not math.isfinite(mean):
        return "–"
    return f"{100 * mean:.1f} ± {100 * sd:.1f} ({s.repeats})" if math.isfinite(sd) else f"{100 * mean:.1f} (1)"


def _pct(x: float | None, signed: bool = False) -> str:
    if x is None or not math.isfinite(x):
        return "–"
    return f"{100 * x:+.1f}%" if signed else f"{100 * x:.1f}%"


def format_table(summaries: list[ArmSummary]) -> str:
    """A Markdown table: SR with 95% CI, steps, latency, samples and calls, gains vs the baseline
    and the paired comparison with it (episodes won and lost against it, exact McNemar p)."""
    base = next((s.baseline for s in summaries if s.baseline), None)
    rel = f"vs {base}: SR / latency" if base else "relative SR / latency"
    paired = f"paired vs {base}: won / lost (McNemar p)" if base else "paired"
    reps = any(s.repeats > 1 for s in summaries)
    rep_head = " SR mean ± s.d. (repeats) |" if reps else ""
    head = (f"| arm | success | SR | 95% CI |{rep_head} mean steps | decision ms (mean / p50 / p95) | step ms | "
            f"samples/decision (R / A) | calls/decision | accept / explore / fallback (%) | {rel} | {paired} | "
            f"verifier failures (R / A / F) | errors |")
    lines = [head, "|---|---|---|---|" + ("---|" if reps else "") + "---|---|---|---|---|---|---|---|---|---|"]
    for s in summaries:
        star = "*" if s.latency_scope != "decision" else ""
        lines.append(
            f"| {s.arm} | {s.successes}/{s.episodes} | {_pct(s.success_rate)} | "
            f"[{100 * s.ci[0]:.1f}, {100 * s.ci[1]:.1f}] | " + (f"{repeat_cell(s)} | " if reps else "")
            + f"{s.mean_steps:.1f} | "
            f"{1e3 * s.decision_latency_mean:.2f} / {1e3 * s.decision_latency_p50:.2f} / "
            f"{1e3 * s.decision_latency_p95:.2f}{star} | {1e3 * s.step_latency_mean:.2f} | "
            f"{s.reasoning_samples_per_decision:.1f} / {s.samples_per_decision:.1f} | "
            f"{s.model_calls_per_decision:.1f} | {mode_cell(s)} | "
            f"{_pct(s.rel_sr_gain, True)} / {_pct(s.rel_latency_increase, True)} | "
            f"{s.paired.cell() if s.paired else '–'} | {failure_cell(s)} | {s.errors} |"
        )
    if any(s.latency_scope != "decision" for s in summaries):
        lines.append("\n\\* no verified decision steps: latency and per-decision counts over all steps.")
    if reps:
        lines.append("\nSR and 95% CI pool every repeat's episodes (Wilson); mean ± s.d. is over the repeats' SRs.")
    if any(any(s.failures.values()) for s in summaries):
        lines.append("\nVerifier failures: reasoning traces whose S_c, and candidates whose S_a, is a failure (no verdict: "
                     "an unparsable answer, a backend error) scored as the worst, and unusable feedback.")
    return "\n".join(lines)


def dump_summaries(summaries: list[ArmSummary]) -> str:
    return json.dumps([s.as_dict() for s in summaries], indent=2)
