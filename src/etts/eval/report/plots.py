"""Report figures as PNG bytes (matplotlib's object API on the Agg canvas: no display, no pyplot)."""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from etts.eval.report.diagnostics import ScoreDiagnostic
from etts.eval.report.metrics import ArmSummary

GROUP_COLOURS = {"method": "#1f77b4", "ablation": "#7f7f7f", "sweep": "#2ca02c"}


def _figure(w: float = 6.4, h: float = 4.2) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _png(fig: Any, layout: bool = True) -> bytes:
    buf = io.BytesIO()
    if layout:
        fig.tight_layout()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _sr_err(summaries: Sequence[ArmSummary]) -> tuple[np.ndarray, np.ndarray]:
    sr = np.array([100 * s.success_rate if math.isfinite(s.success_rate) else np.nan for s in summaries])
    lo = np.array([100 * s.ci[0] for s in summaries])
    hi = np.array([100 * s.ci[1] for s in summaries])
    return sr, np.vstack([np.maximum(sr - lo, 0), np.maximum(hi - sr, 0)])


def sr_vs_latency_figure(summaries: Sequence[ArmSummary]) -> Any:
    """The SR-vs-latency figure, laid out, with every arm labelled once and no label on another."""
    fig = _figure(7.6, 4.4)
    ax = fig.add_subplot(1, 1, 1)
    items = [s for s in summaries if s.episodes]
    x = np.array([max(1e3 * s.step_latency_mean, 1e-3) for s in items])
    sr, err = _sr_err(items)
    for k, s in enumerate(items):
        c = GROUP_COLOURS.get(s.group, "#d62728")
        ax.errorbar(x[k], sr[k], yerr=err[:, k : k + 1], fmt="o", color=c, capsize=3, alpha=0.9)
    if len(x) and x.max() / max(x.min(), 1e-9) > 20:
        ax.set_xscale("log")
    ax.set_xlabel("mean latency per control step (ms)")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-8, 112)
    if len(x):  # room for labels left and right of the outermost points
        lo, hi = ax.get_xlim()
        pad = 0.08 * (hi - lo) if ax.get_xscale() == "linear" else 0.0
        ax.set_xlim(lo - pad, hi + pad)
    ax.grid(alpha=0.3)
    handles = [ax.plot([], [], "o", color=c, label=g)[0] for g, c in GROUP_COLOURS.items()
               if any(s.group == g for s in items)]
    if handles:  # outside the axes: never on a point
        ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    ax.set_title("Success rate vs latency")
    fig.tight_layout()
    place_labels(fig, ax, x, sr, [s.arm for s in items])
    return fig


def sr_vs_latency(summaries: Sequence[ArmSummary]) -> bytes:
    """SR (with Wilson 95% bars) against mean step latency, one point per arm."""
    return _png(sr_vs_latency_figure(summaries), layout=False)


#: Label offsets (points) tried in turn: beside the point, then further above and below.
_OFFSETS = [(5, 4, "left", "bottom"), (5, -4, "left", "top"), (-5, 4, "right", "bottom"), (-5, -4, "right", "top")]
_OFFSETS += [(dx, dy * k, ha, va) for k in (3, 5, 7) for dx, dy, ha, va in _OFFSETS]


def place_labels(fig: Any, ax: Any, xs: np.ndarray, ys: np.ndarray, names: Sequence[str]) -> list[Any]:
    """Labels points with `names`, inside the axes and without overlapping each other or a point.

    Points drawn within a few pixels of each other (arms with the same SR and latency) share one
    label, `a, b`. Returns the label artists.
    """
    renderer = fig.canvas.get_renderer()
    finite = [k for k in range(len(names)) if np.isfinite(ys[k])]
    pix = ax.transData.transform(np.column_stack([xs, np.nan_to_num(ys)])) if len(names) else np.zeros((0, 2))
    groups: list[list[Any]] = []  # [pixel x, pixel y, data x, data y, names]
    for k in finite:
        for g in groups:
            if abs(g[0] - pix[k, 0]) < 4 and abs(g[1] - pix[k, 1]) < 4:
                g[4].append(names[k])
                break
        else:
            groups.append([pix[k, 0], pix[k, 1], xs[k], ys[k], [names[k]]])
    frame = ax.get_window_extent(renderer)
    from matplotlib.transforms import Bbox

    taken = [Bbox.from_extents(px - 4, py - 4, px + 4, py + 4) for px, py, *_ in groups]
    labels = []
    for _px, _py, xd, yd, group in sorted(groups, key=lambda g: (-g[1], g[0])):
        fallback = None
        for dx, dy, ha, va in _OFFSETS:
            t = ax.annotate(", ".join(group), (xd, yd), textcoords="offset points", xytext=(dx, dy), ha=ha, va=va,
                            fontsize=7)
            box = t.get_window_extent(renderer)
            inside = frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
            if inside and not any(box.overlaps(o) for o in taken):
                taken.append(box)
                labels.append(t)
                break
            if inside and fallback is None:
                fallback = (dx, dy, ha, va)
            t.remove()
        else:  # crowded: the first position inside the axes, even over another label
            dx, dy, ha, va = fallback or _OFFSETS[0]
            labels.append(ax.annotate(", ".join(group), (xd, yd), textcoords="offset points", xytext=(dx, dy),
                                      ha=ha, va=va, fontsize=7))
    return labels


def sweep_plot(family: str, axis: str, points: Sequence[tuple[Any, ArmSummary]]) -> bytes:
    """SR (Wilson bars) and decision latency against one swept value."""
    fig = _figure(5.6, 3.8)
    ax = fig.add_subplot(1, 1, 1)
    values = [v for v, _ in points]
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    x = np.array(values, dtype=float) if numeric else np.arange(len(values), dtype=float)
    summaries = [s for _, s in points]
    sr, err = _sr_err(summaries)
    ax.errorbar(x, sr, yerr=err, fmt="o-", color="#1f77b4", capsize=3, label="success rate")
    ax.set_ylabel("success rate (%)", color="#1f77b4")
    ax.set_ylim(-5, 105)
    if not numeric:
        ax.set_xticks(x, [str(v) for v in values])
    ax.set_xlabel(axis)
    ax2 = ax.twinx()
    ax2.plot(x, [1e3 * s.decision_latency_mean for s in summaries], "s--", color="#ff7f0e", label="latency")
    ax2.set_ylabel("decision latency (ms)", color="#ff7f0e")
    ax.grid(alpha=0.3)
    ax.set_title(f"{family}: sweep over {axis}")
    return _png(fig)


def reliability_plot(diags: Sequence[ScoreDiagnostic]) -> bytes:
    """Reliability diagrams (score bin mean vs positive rate), one panel per target."""
    targets = sorted({d.target for d in diags})
    fig = _figure(4.2 * max(len(targets), 1), 4.8)
    for k, target in enumerate(targets or ["episode success"]):
        ax = fig.add_subplot(1, max(len(targets), 1), k + 1)
        ax.plot([0, 1], [0, 1], ":", color="grey", label="calibrated")
        for d in diags:
            if d.target != target:
                continue
            ok = d.curve.counts > 0
            auc = "n/a" if d.auroc is None else f"{d.auroc:.2f}"
            ax.plot(d.curve.mean_score[ok], d.curve.positive_rate[ok], "o-", label=f"{d.score} (AUROC {auc})")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_xlabel("score")
        ax.set_ylabel(f"fraction: {target}")
        ax.set_title(f"vs {target}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), frameon=False)  # under the axes
    return _png(fig)
