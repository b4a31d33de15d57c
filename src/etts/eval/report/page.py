"""`etts report DIR`: a Markdown page and a self-contained HTML page from a run's results store.

Everything is computed from `DIR/results.sqlite` (and the raw videos under `DIR/videos/raw`):
the paper-style method × task table, the ablation table, efficiency and per-component timing,
SR-vs-latency, one plot per swept parameter, verifier diagnostics and annotated rollout videos.
The Markdown references `DIR/report_files/*.png` and `DIR/videos/annotated/*.mp4`; the HTML inlines
the same images and videos as base64, so it can be mailed or archived alone.
"""

from __future__ import annotations

import base64
import datetime
import html
import re
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etts.eval.report import groups, plots, tables
from etts.eval.report.diagnostics import critique_stats, verifier_diagnostics
from etts.eval.report.metrics import ArmSummary, summarize_store
from etts.eval.report.paired import compare, format_p
from etts.eval.store import provenance
from etts.eval.store.files import write_atomic
from etts.eval.store.reader import Run, read_run
from etts.eval.store.rows import EpisodeRow


@dataclass
class Block:
    """One element of the page: `h2`/`p` text, a table, a PNG image or an MP4 video."""

    kind: str
    text: str = ""
    table: tables.Table | None = None
    data: bytes = b""
    path: str = ""  # relative to the run directory


def _natural(name: str) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def _headline(summaries: list[ArmSummary], reference: str | None) -> str:
    ref = next((s for s in summaries if s.arm == reference), None)
    if ref is None or ref.baseline is None or ref.rel_sr_gain is None:
        return ""
    base = next(s for s in summaries if s.arm == ref.baseline)
    lat = ref.rel_latency_increase
    lat_text = f"{100 * lat:+.1f}% latency per step" if lat is not None else "latency change undefined"
    text = (f"{ref.arm} vs {base.arm}: success {100 * base.success_rate:.1f}% → {100 * ref.success_rate:.1f}% "
            f"({100 * ref.rel_sr_gain:+.1f}% relative) for {lat_text}.")
    if ref.paired is not None:
        pr = ref.paired
        text += (f" On the {pr.pairs} episodes both finished, {ref.arm} alone solved {pr.wins} and {base.arm} alone "
                 f"{pr.losses} (exact McNemar {format_p(pr.p_value)}).")
    return text


def _sweep_blocks(summaries: list[ArmSummary]) -> list[Block]:
    families: dict[str, list[ArmSummary]] = defaultdict(list)
    for s in summaries:
        if s.sweep:
            families[s.family].append(s)
    blocks: list[Block] = []
    for family, arms in families.items():
        for axis in arms[0].sweep:
            points = [(s.sweep[axis], s) for s in arms if axis in s.sweep]
            if len(arms[0].sweep) > 1:  # a grid: plot each axis at the other axes' first values
                others = {k: v for k, v in arms[0].sweep.items() if k != axis}
                points = [(s.sweep[axis], s) for s in arms if all(s.sweep.get(k) == v for k, v in others.items())]
            blocks.append(Block("h3", f"{family}: {axis}"))
            blocks.append(Block("table", table=tables.sweep_table(axis, points)))
            blocks.append(Block("img", f"{family} over {axis}", data=plots.sweep_plot(family, axis, points),
                                path=f"report_files/sweep_{_slug(family)}_{_slug(axis)}.png"))
    return blocks


def _n(count: int, word: str) -> str:
    return f"{count} {word}{'s' * (count != 1)}"


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "_"


def _video_blocks(run: Run, run_dir: Path, max_videos: int) -> list[Block]:
    from etts.eval.videos import annotate_video, video_relpath

    configs = {a.name: a.config for a in run.arms()}
    by_arm: dict[str, list[EpisodeRow]] = defaultdict(list)
    for e in run.episodes():
        if e.video and (run_dir / e.video).is_file():
            by_arm[e.arm].append(e)
    order = [a for a in configs if a in by_arm] + [a for a in by_arm if a not in configs]
    picked = [sorted(by_arm[a], key=lambda e: (_natural(e.task), e.episode))[0] for a in order][:max_videos]
    blocks = []
    for e in picked:
        cfg = configs.get(e.arm, {})
        out = run_dir / video_relpath(e.key, "annotated")
        raw = run_dir / str(e.video)
        if not out.is_file() or out.stat().st_mtime < raw.stat().st_mtime:
            annotate_video(raw, run.episode_steps(e.key), out, fps=int(cfg.get("video_fps", 10)),
                           threshold=(cfg.get("strategy") or {}).get("threshold"))
        outcome = "success" if e.success else ("error" if not e.ok else "failure")
        caption = f"{e.arm} — {e.task} episode {e.episode}: {outcome} in {e.steps} steps"
        blocks.append(Block("video", caption, data=out.read_bytes(), path=str(out.relative_to(run_dir))))
    return blocks


MAX_ERRORS = 20


def _last_line(tb: str | None) -> str:
    lines = [ln.strip() for ln in (tb or "").strip().splitlines() if ln.strip()]
    return lines[-1][:200] if lines else ""


def _task_blocks(summaries: list[ArmSummary], tasks: list[str], episodes: list[EpisodeRow],
                 reference: str | None) -> list[Block]:
    instructions = {e.task: e.instruction for e in episodes}
    methods = [s for s in summaries if s.group != "ablation"]
    ablations = [s for s in summaries if s.group == "ablation"]
    b = [Block("h2", "Success rate by task"),
         Block("table", table=tables.task_table(methods or summaries, tasks)),
         Block("table", table=tables.Table(["Task", "Instruction"], [[t, instructions.get(t, "")] for t in tasks]))]
    ref = next((s for s in summaries if s.arm == reference), None)
    if ablations:
        arms = ([ref] if ref is not None else []) + ablations
        paired = {s.arm: pr for s in ablations if ref is not None and (pr := compare(episodes, s.arm, ref.arm))}
        b += [Block("h2", "Ablations"), Block("table", table=tables.task_table(arms, tasks, reference=ref, paired=paired))]
    return b


def _diagnostic_blocks(run: Run, summaries: list[ArmSummary]) -> list[Block]:
    diags = verifier_diagnostics(run)
    b = [Block("h2", "Verifier diagnostics")]
    if not diags:
        b.append(Block("p", "No verified decision steps with verifier scores."))
    else:
        pooled = [d for d in diags if d.arm == "all"]
        b += [Block("table", table=tables.diagnostics_table(diags)),
              Block("img", "reliability", data=plots.reliability_plot(pooled), path="report_files/reliability.png")]
    if any(any(s.failures.values()) for s in summaries):
        b += [Block("h3", "Verifier failures"), Block("table", table=tables.failure_table(summaries))]
    if stats := critique_stats(run.steps()):
        b += [Block("h3", "Critiques"), Block("table", table=tables.critique_table(stats))]
    return b


def history_table(run: Run, episodes: list[EpisodeRow]) -> tables.Table | None:
    """Per arm with a history window (K > 0): the H_t pairs its verifier and advisor read per
    verified decision, and whether K had any effect (None when no arm has a window)."""
    rows, blind = [], []
    for arm in run.arms():
        k = int((arm.config.get("strategy") or {}).get("history") or 0)
        if k <= 0:
            continue
        mine = [e for e in episodes if e.arm == arm.name and e.ok]
        decisions = sum(e.decisions for e in mine)
        read = sum(int(e.calls.get("history_pairs", 0)) for e in mine)
        if decisions and not read:
            blind.append(arm.name)
        rows.append([arm.name, str(k), f"{read / decisions:.1f}" if decisions else "–",
                     "no: its verifier and advisor read no history" if decisions and not read else "yes"])
    if not rows:
        return None
    note = (f"K has no effect on {', '.join(blind)}: the same episodes run with any K." if blind else "")
    return tables.Table(["Arm", "K", "H_t pairs read / decision", "K matters"], rows, note=note)


def _png(frame: Any) -> bytes:
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(frame).save(buf, format="PNG")
    return buf.getvalue()


def _batch_blocks(run: Run, run_dir: Path) -> list[Block]:
    """The paper's representative-batches table for picked decisions of every E-TTS arm."""
    from etts.eval.report.batches import representative_batches

    picked = representative_batches(run, run_dir)
    if not picked:
        return []
    b = [Block("h2", "Representative batches"),
         Block("p", "Per picked decision of each E-TTS arm, one row per sampled batch: the trace's S_c, the "
                    "batch-best action's raw S_a and normalised Ŝ_a, the joint score S, whether it passed η, "
                    "what happened, and the feedback written after the batch (the paper's appendix table).")]
    for bt in picked:
        b += [Block("h3", bt.caption), Block("table", table=bt.table)]
        if bt.frame is not None:
            b.append(Block("img", f"frame: {bt.caption}", data=_png(bt.frame), path=f"report_files/batches_{_slug(bt.slug)}.png"))
    return b


def stand_in_blocks(episodes: list[EpisodeRow]) -> list[Block]:
    """What the env stood in for assets its install lacks (an episode's `stand_ins` info: SimplerEnv's
    missing table, overlay photo or visual mesh), with how many episodes ran with each, and the
    per-arm rate of partial success where the env reports one: stated beside every number above."""
    used: dict[tuple[str, str], int] = {}
    partial: dict[str, list[bool]] = {}
    for e in episodes:
        for s in e.info.get("stand_ins") or []:
            if isinstance(s, dict):
                key = (str(s.get("asset", "")), str(s.get("stand_in", "")))
                used[key] = used.get(key, 0) + 1
        if isinstance(e.info.get("partial_success"), bool) and e.ok:
            partial.setdefault(e.arm, []).append(e.info["partial_success"])
    b: list[Block] = []
    if used:
        rows = [[asset, text, str(n)] for (asset, text), n in sorted(used.items())]
        b += [Block("h2", "Stand-in assets"),
              Block("p", "The env's install lacks these assets; every episode below ran with the stand-in named, "
                         "so its numbers are not those of the original assets."),
              Block("table", table=tables.Table(["Asset", "Stand-in", "Episodes"], rows))]
    if partial:
        rows = [[arm, f"{sum(v)}/{len(v)}"] for arm, v in partial.items()]
        b += [Block("h3", "Partial success"), Block("table", table=tables.Table(["Arm", "Partial success"], rows))]
    return b


def _error_blocks(episodes: list[EpisodeRow]) -> list[Block]:
    errors = [e for e in episodes if not e.ok]
    if not errors:
        return []
    rows = [[e.arm, e.task, str(e.episode), _last_line(e.error)] for e in errors[:MAX_ERRORS]]
    note = f"First {MAX_ERRORS} shown; full tracebacks in `episodes.error`." if len(errors) > MAX_ERRORS else ""
    return [Block("h2", f"Errors ({len(errors)} episodes)"),
            Block("table", table=tables.Table(["Arm", "Task", "Episode", "Error"], rows, note=note))]


def _environment_blocks(envs: list[dict[str, Any]]) -> list[Block]:
    """The package versions the episodes ran under; a warning when the store mixes several."""
    if not envs:
        return []
    if len(envs) == 1:
        return [Block("p", f"Software: {provenance.describe(envs[0])}.")]
    changes = "; ".join(dict.fromkeys(c for e in envs[1:] for c in provenance.differences(envs[0], e)))
    return [Block("p", f"Software: {provenance.describe(envs[-1])} (latest). This store was filled under "
                       f"{len(envs)} package environments ({changes}); the same episode can differ between them.")]


def build_blocks(run: Any, run_dir: Path, max_videos: int = 12) -> list[Block]:
    """The page's content, in order (`run`: a `Run`, or an open results store)."""
    run = run if isinstance(run, Run) else read_run(run)
    plan = run.plan
    summaries = summarize_store(run)
    episodes = run.episodes()
    tasks = sorted({e.task for e in episodes}, key=_natural)
    b: list[Block] = [Block("h1", f"Run {plan.get('name', run_dir.name)}")]
    b.append(Block("p", f"{_n(len(summaries), 'arm')}, {_n(len(tasks), 'task')}, {_n(len(episodes), 'episode')} "
                        f"({_n(sum(s.errors for s in summaries), 'error')}). Baseline: {plan.get('baseline', '–')}."))
    if head := _headline(summaries, plan.get("reference")):
        b.append(Block("p", head))
    b += _environment_blocks(provenance.environments(run.store))
    b += _task_blocks(summaries, tasks, episodes, plan.get("reference"))
    for title, table in groups.group_tables(episodes):
        b += [Block("h2", title), Block("table", table=table)]
    b += [Block("h2", "Efficiency"), Block("table", table=tables.efficiency_table(summaries))]
    if any(s.episodes for s in summaries):
        b.append(Block("img", "SR vs latency", data=plots.sr_vs_latency(summaries), path="report_files/sr_vs_latency.png"))
    else:
        b.append(Block("p", "No episode finished without an error, so there is no success rate to plot against "
                            "latency; the Errors section below lists what failed."))
    b += [Block("h3", "Time per component"), Block("table", table=tables.component_table(summaries))]
    if (hist := history_table(run, episodes)) is not None:
        b += [Block("h3", "History buffer"), Block("table", table=hist)]
    if sweeps := _sweep_blocks(summaries):
        b += [Block("h2", "Parameter sweeps"), *sweeps]
    b += _diagnostic_blocks(run, summaries)
    b += _batch_blocks(run, run_dir)
    b += stand_in_blocks(episodes)
    b += _error_blocks(episodes)
    if videos := _video_blocks(run, run_dir, max_videos):
        b.append(Block("h2", "Rollouts"))
        b.append(Block("p", "Under each frame: the step's mode and executed reasoning, and the candidate scores "
                            "of the latest verified decision (executed in green, threshold η dashed)."))
        b.extend(videos)
    return b


def render_markdown(blocks: list[Block]) -> str:
    out = []
    for bl in blocks:
        if bl.kind in ("h1", "h2", "h3"):
            out.append("#" * int(bl.kind[1]) + " " + bl.text)
        elif bl.kind == "p":
            out.append(bl.text)
        elif bl.kind == "table" and bl.table is not None:
            out.append(bl.table.to_markdown())
        elif bl.kind == "img":
            out.append(f"![{bl.text}]({bl.path})")
        elif bl.kind == "video":
            out.append(f"[{bl.text}]({bl.path})")
    return "\n\n".join(out) + "\n"


CSS = """body{font-family:system-ui,sans-serif;max-width:1360px;margin:1.5em auto;padding:0 1em;color:#222}
.tbl{max-width:100%;overflow-x:auto;margin:.8em 0}table{border-collapse:collapse;font-size:11.5px}
td,th{border:1px solid #ccc;padding:2px 4px;text-align:right}td{white-space:nowrap}td.t{text-align:left;white-space:normal}
th{background:#f3f3f3;vertical-align:bottom;max-width:10em}th.t{text-align:left}.note{color:#666;font-size:12px}
figure{display:inline-block;margin:.5em;vertical-align:top}img{max-width:100%}figcaption{font-size:12px;color:#555}
figure.rollout figcaption{max-width:320px}.vc{display:flex;gap:6px;align-items:center;font-size:12px}.vc input{flex:1}"""

#: The rollouts' own controls, under each video: native controls would cover the annotation panel.
VIDEO_JS = """for (const f of document.querySelectorAll('figure.rollout')) {
  const v = f.querySelector('video'), b = f.querySelector('button'), r = f.querySelector('input');
  b.textContent = v.paused ? 'play' : 'pause';
  b.onclick = () => { if (v.paused) { v.play().catch(() => {}); } else { v.pause(); } };
  v.onplay = () => { b.textContent = 'pause'; };
  v.onpause = () => { b.textContent = 'play'; };
  v.ontimeupdate = () => { if (v.duration) { r.value = Math.round(1000 * v.currentTime / v.duration); } };
  r.oninput = () => { v.pause(); if (v.duration) { v.currentTime = r.value / 1000 * v.duration; } };
}"""


def render_html(blocks: list[Block], title: str) -> str:
    parts = []
    for bl in blocks:
        t = html.escape(bl.text)
        if bl.kind in ("h1", "h2", "h3"):
            parts.append(f"<{bl.kind}>{t}</{bl.kind}>")
        elif bl.kind == "p":
            parts.append(f"<p>{t}</p>")
        elif bl.kind == "table" and bl.table is not None:
            parts.append(bl.table.to_html())
        elif bl.kind == "img":
            src = "data:image/png;base64," + base64.b64encode(bl.data).decode()
            parts.append(f'<figure><img src="{src}" alt="{t}"></figure>')
        elif bl.kind == "video":
            src = "data:video/mp4;base64," + base64.b64encode(bl.data).decode()
            parts.append(f'<figure class="rollout"><video autoplay loop muted playsinline src="{src}"></video>'
                         '<div class="vc"><button type="button">play</button><input type="range" min="0" max="1000" '
                         f'value="0" aria-label="position"></div><figcaption>{t}</figcaption></figure>')
    stamp = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    return (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{CSS}</style></head><body>\n" + "\n".join(parts)
            + f"\n<p class='note'>Generated by etts report, {stamp}.</p>\n"
            + (f"<script>\n{VIDEO_JS}\n</script>\n" if any(bl.kind == "video" for bl in blocks) else "")
            + "</body></html>\n")


def write_report(run_dir: str | Path, max_videos: int = 12) -> tuple[Path, Path]:
    """Writes `DIR/report.md` (+ `DIR/report_files/`) and `DIR/report.html`; returns both paths."""
    run_dir = Path(run_dir)
    db = run_dir / "results.sqlite"
    if not db.is_file():
        raise FileNotFoundError(f"{db} not found: is {run_dir} a run directory?")
    with read_run(db) as run:
        blocks = build_blocks(run, run_dir, max_videos)
        title = str(run.plan.get("name", run_dir.name))
    for bl in blocks:
        if bl.kind == "img":
            path = run_dir / bl.path
            path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(path, bl.data)
    md, page = run_dir / "report.md", run_dir / "report.html"
    write_atomic(md, render_markdown(blocks))
    write_atomic(page, render_html(blocks, f"etts report: {title}"))
    return md, page
