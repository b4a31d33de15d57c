"""Report tables: one `Table` value rendered to Markdown and to HTML, and the builders of each table."""

from __future__ import annotations

import html
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from etts.eval.report.diagnostics import CritiqueStat, ScoreDiagnostic
from etts.eval.report.metrics import COMPONENTS, ArmSummary, failure_cell, mode_cell, repeat_cell
from etts.eval.report.paired import Paired


@dataclass
class Table:
    """Headers, string cells and the (row, column) cells to set in bold."""

    headers: list[str]
    rows: list[list[str]]
    bold: set[tuple[int, int]] = field(default_factory=set)
    note: str = ""

    def to_markdown(self) -> str:
        def cell(r: int, c: int, v: str) -> str:
            v = v.replace("|", "\\|")
            return f"**{v}**" if (r, c) in self.bold and v not in ("", "–") else v

        lines = ["| " + " | ".join(self.headers) + " |", "|" + "---|" * len(self.headers)]
        lines += ["| " + " | ".join(cell(r, c, v) for c, v in enumerate(row)) + " |" for r, row in enumerate(self.rows)]
        if self.note:
            lines += ["", self.note]
        return "\n".join(lines)

    def text_columns(self) -> set[int]:
        """Columns holding words rather than numbers (left-aligned in HTML; prose may wrap)."""
        return {c for c in range(len(self.headers)) if c == 0 or any(
            len(row) > c and _WORDS.search(row[c]) for row in self.rows)}

    def to_html(self) -> str:
        """A `<table>` in a `<div class="tbl">` that scrolls sideways rather than run off the page."""
        text = self.text_columns()
        head = "".join(f"<th class='t'>{html.escape(h)}</th>" if c in text else f"<th>{html.escape(h)}</th>"
                       for c, h in enumerate(self.headers))
        body = []
        for r, row in enumerate(self.rows):
            cells = []
            for c, v in enumerate(row):
                inner = f"<b>{html.escape(v)}</b>" if (r, c) in self.bold else html.escape(v)
                cells.append(f"<td class='t'>{inner}</td>" if c in text else f"<td>{inner}</td>")
            body.append("<tr>" + "".join(cells) + "</tr>")
        note = f"<p class='note'>{html.escape(self.note)}</p>" if self.note else ""
        return f"<div class='tbl'><table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table></div>{note}"


_WORDS = re.compile(r"[A-Za-z]{3,}")


#: From this many task columns on, a task table drops the tasks' common `suite/` prefix from its headers.
SHORT_HEADERS_FROM = 5


def common_prefix(tasks: Sequence[str]) -> str:
    """`libero_object/` when every task name starts with it (and something follows), else ``."""
    if len(tasks) < SHORT_HEADERS_FROM:
        return ""
    head = tasks[0].rsplit("/", 1)[0] + "/" if "/" in tasks[0] else ""
    return head if head and all(t.startswith(head) and len(t) > len(head) for t in tasks) else ""


def _pct(x: float | None, signed: bool = False) -> str:
    if x is None or not math.isfinite(x):
        return "–"
    return f"{100 * x:+.1f}%" if signed else f"{100 * x:.1f}"


def average_sr(s: ArmSummary, tasks: Sequence[str]) -> float:
    """The paper's average: the mean of the per-task success rates (tasks the arm ran)."""
    rates = [s.task_rate(t) for t in tasks if s.per_task.get(t, [0, 0])[1]]
    return sum(rates) / len(rates) if rates else float("nan")


def _bold_best(values: list[list[float]]) -> set[tuple[int, int]]:
    """(row, col) of the column maxima (every tied row)."""
    bold = set()
    for c in range(len(values[0]) if values else 0):
        col = [v[c] for v in values]
        finite = [v for v in col if math.isfinite(v)]
        if finite:
            best = max(finite)
            bold |= {(r, c + 1) for r, v in enumerate(col) if math.isfinite(v) and abs(v - best) < 1e-12}
    return bold


def task_table(summaries: Sequence[ArmSummary], tasks: Sequence[str], reference: ArmSummary | None = None,
               paired: Mapping[str, Paired] | None = None) -> Table:
    """Method × task SR (%) and the average, best of each column in bold; with `reference`, the
    change of the average against it (the ablation table), and with `paired` (arm → its paired
    comparison with `reference`) the episodes won and lost against it."""
    prefix = common_prefix(tasks)
    headers = ["Method", *(t.removeprefix(prefix) for t in tasks), "Average"] + (["Δ avg vs " + reference.arm] if reference else [])
    if reference and paired is not None:
        headers.append(f"paired vs {reference.arm}: won / lost (p)")
    values = [[s.task_rate(t) for t in tasks] + [average_sr(s, tasks)] for s in summaries]
    ref_avg = average_sr(reference, tasks) if reference else float("nan")
    rows = []
    for s, v in zip(summaries, values, strict=True):
        row = [s.arm, *(_pct(x) for x in v)]
        if reference:
            row.append("–" if s is reference else f"{100 * (v[-1] - ref_avg):+.1f} pt")
            if paired is not None:
                row.append(paired[s.arm].cell() if s.arm in paired else "–")
        rows.append(row)
    named = f"; column k is task {prefix}k" if prefix else ""
    return Table(headers, rows, _bold_best(values), note=f"Success rate (%) per task{named}; best of each column in bold.")


def efficiency_table(summaries: Sequence[ArmSummary]) -> Table:
    """SR with CI, steps, latency, samples and calls per decision, and the gains vs the baseline."""
    base = next((s.baseline for s in summaries if s.baseline), None)
    reps = any(s.repeats > 1 for s in summaries)
    headers = ["Arm", "SR (%)", "95% CI", *(["SR mean ± s.d. (repeats)"] if reps else []), "episodes", "mean steps", "decision ms mean", "p50", "p95",
               "step ms", "R samples/dec", "A samples/dec", "model calls/dec",
               f"rel. SR vs {base}" if base else "rel. SR", "rel. latency",
               f"paired vs {base}: won / lost (p)" if base else "paired", "accept / explore / fallback (%)",
               "verifier failures (R / A / F)", "errors"]
    rows = []
    for s in summaries:
        star = "*" if s.latency_scope != "decision" else ""
        rows.append([
            s.arm, _pct(s.success_rate), f"[{100 * s.ci[0]:.1f}, {100 * s.ci[1]:.1f}]",
            *([repeat_cell(s)] if reps else []), str(s.episodes),
            "–" if math.isnan(s.mean_steps) else f"{s.mean_steps:.1f}", f"{1e3 * s.decision_latency_mean:.2f}{star}", f"{1e3 * s.decision_latency_p50:.2f}",
            f"{1e3 * s.decision_latency_p95:.2f}", f"{1e3 * s.step_latency_mean:.2f}",
            f"{s.reasoning_samples_per_decision:.1f}", f"{s.samples_per_decision:.1f}",
            f"{s.model_calls_per_decision:.1f}", _pct(s.rel_sr_gain, True), _pct(s.rel_latency_increase, True),
            s.paired.cell() if s.paired else "–", mode_cell(s), failure_cell(s), str(s.errors),
        ])
    note = ("Decision latency over verified decision steps (* = no decision steps: over all steps). "
            "Step ms: mean over every control step; the relative latency increase is computed on it. "
            "Paired: episodes (same task, init state and seeds) this arm solved and the baseline did not / "
            "the reverse, with the exact two-sided McNemar p-value. Accept / explore / fallback: share of the "
            "verified decisions whose executed pair was accepted above η, a random ε pick, or the best of all "
            "batches after M rejections (the baselines' argmax counts as accept). Verifier failures: reasoning "
            "traces whose S_c / candidates whose S_a is a failure (no verdict) / unusable feedback."
            + (" SR and 95% CI pool every repeat's episodes; mean ± s.d. is over the repeats' SRs." if reps else ""))
    return Table(headers, rows, note=note)


def component_table(summaries: Sequence[ArmSummary]) -> Table:
    """Mean time per decision (ms) by component."""
    headers = ["Arm", *COMPONENTS, "total"]
    rows = [[s.arm, *(f"{s.component_ms.get(c, 0.0):.3f}" for c in COMPONENTS), f"{1e3 * s.decision_latency_mean:.3f}"]
            for s in summaries]
    return Table(headers, rows, note="Milliseconds per decision step; `engine` is time outside model calls.")


def failure_table(summaries: Sequence[ArmSummary]) -> Table:
    """Verifier failures per arm and component (the efficiency table's R / A / F cell, spelled out)."""
    keys = ("reasoning_verifier", "action_verifier", "feedback")
    rows = [[s.arm, *(str(s.failures.get(k, 0)) for k in keys), str(s.decisions)] for s in summaries]
    return Table(["Arm", "reasoning verifier (traces)", "action verifier (candidates)", "feedback (unusable)",
                  "decisions"], rows,
                 note="A failure is a score without a verdict (an answer with neither yes nor no, a backend error, a "
                      "non-finite value): it is kept in the record (`s_c_ok` / `s_a_ok` and a note per candidate) and "
                      "scored as the worst (S_c = 0, S_a = -inf); unusable feedback is an advisor output too empty or "
                      "garbled to use.")


def sweep_table(axis: str, points: Sequence[tuple[object, ArmSummary]]) -> Table:
    values = [[s.success_rate] for _, s in points]
    rows = [[str(v), s.arm, _pct(s.success_rate), f"[{100 * s.ci[0]:.1f}, {100 * s.ci[1]:.1f}]",
             f"{1e3 * s.decision_latency_mean:.2f}", f"{s.reasoning_samples_per_decision:.1f} / {s.samples_per_decision:.1f}"]
            for v, s in points]
    bold = {(r, 2) for (r, _c) in _bold_best(values)}
    return Table([axis, "arm", "SR (%)", "95% CI", "decision ms", "samples R / A per decision"], rows, bold)


def diagnostics_table(diags: Sequence[ScoreDiagnostic]) -> Table:
    rows = [[str(x) for x in d.row()] for d in diags]
    return Table(["Arm", "score", "target", "n", "positives", "AUROC", "ECE"], rows,
                 note="AUROC 0.5 = no better than chance; ECE: expected calibration error over 10 bins.")


def critique_table(stats: Sequence[CritiqueStat]) -> Table:
    """Critiques per arm; the columns about the embedded advisor's templated phrasing only when
    some critique has it (a tabletop or VLM advisor's free text never does)."""
    rows = [[str(x) for x in st.row()] for st in stats]
    if not any(st.templated for st in stats):
        return Table(["Arm", "decisions with critiques", "critiques"], [r[:3] for r in rows],
                     note="Decision steps with at least one critique, and critiques written.")
    return Table(["Arm", "decisions with critiques", "critiques", "templated", "restate the trace", "change the subtask"], rows,
                 note="Templated: names a subtask and a move (the embedded advisor's phrasing). A critique that restates "
                      "the rejected trace's own subtask and move gives the policy nothing new to sample.")
