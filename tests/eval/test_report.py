"""`etts report`: Markdown + self-contained HTML with valid tables, PNGs and MP4s."""

from __future__ import annotations

import base64
import io
import re
from html.parser import HTMLParser

import pytest
from PIL import Image

from etts.cli import main
from etts.eval.report.page import write_report
from etts.eval.videos import read_mp4

VOID = {"meta", "img", "br", "hr", "link", "input", "source"}


class _Checker(HTMLParser):
    """Fails on unbalanced tags; collects data URIs of images and videos."""

    def __init__(self) -> None:
        super().__init__()
        self.stack: list[str] = []
        self.images: list[bytes] = []
        self.videos: list[bytes] = []
        self.bold: list[str] = []
        self._in_b = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.images.append(base64.b64decode(a["src"].removeprefix("data:image/png;base64,")))
            assert a["src"].startswith("data:image/png;base64,")
        if tag == "video":
            assert a["src"].startswith("data:video/mp4;base64,")
            self.videos.append(base64.b64decode(a["src"].split(",", 1)[1]))
        if tag == "b":
            self._in_b = True
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, f"unbalanced </{tag}> after {self.stack[-3:]}"
        self.stack.pop()
        if tag == "b":
            self._in_b = False

    def handle_data(self, data):
        if self._in_b:
            self.bold.append(data)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    rc = main(["run", "tabletop_table", "--out", str(out), "--episodes", "2", "--videos", "1", "--no-progress",
               "--set", "tasks=[tabletop/0, tabletop/1]"])
    assert rc == 0
    return out


def test_run_writes_the_report(run_dir):
    assert (run_dir / "report.md").is_file() and (run_dir / "report.html").is_file()


def test_html_is_self_contained_and_parses(run_dir, tmp_path):
    page = (run_dir / "report.html").read_text()
    assert not re.search(r'src="(?!data:)', page)  # nothing fetched from outside the page
    c = _Checker()
    c.feed(page)
    c.close()
    assert c.stack == []
    frames = page.count('alt="frame: ')  # the representative batches' frames
    assert frames > 0 and len(c.images) == 2 + frames  # SR vs latency, reliability (no sweep here), frames
    for png in c.images:
        Image.open(io.BytesIO(png)).verify()
    assert len(c.videos) == 10  # one annotated rollout per arm
    (tmp_path / "v.mp4").write_bytes(c.videos[0])
    frames = read_mp4(tmp_path / "v.mp4")
    assert len(frames) > 5 and frames[0].shape[0] > 64  # scene upscaled plus the annotation panel
    assert c.bold  # best-of-column cells


def test_markdown_has_paper_tables_and_files(run_dir):
    md = (run_dir / "report.md").read_text()
    for heading in ("## Success rate by task", "## Ablations", "## Efficiency", "## Verifier diagnostics", "## Rollouts"):
        assert heading in md
    main_table = md.split("## Success rate by task")[1].split("##")[0]
    assert "| Method | tabletop/0 | tabletop/1 | Average |" in main_table
    assert "| etts |" in main_table and "| wo_feedback |" not in main_table
    ablations = md.split("## Ablations")[1].split("## Efficiency")[0]
    assert "| wo_feedback |" in ablations
    assert "paired vs etts: won / lost (p)" in ablations  # ablations are paired with the full method
    assert "paired vs base: won / lost (p)" in md.split("## Efficiency")[1]
    assert "episodes both finished" in md.split("## Success rate by task")[0]  # the headline's paired counts
    assert "**" in main_table
    for rel in re.findall(r"\]\(([^)]+\.(?:png|mp4))\)", md):
        assert (run_dir / rel).is_file(), rel
    for png in (run_dir / "report_files").glob("*.png"):
        with Image.open(png) as im:
            im.verify()
    assert "AUROC" in md and "reasoning label" in md
    assert "### Critiques" in md and "| etts |" in md.split("### Critiques")[1]


def test_report_holds_the_papers_representative_batches_table(run_dir):
    import json
    import sqlite3

    md = (run_dir / "report.md").read_text()
    section = md.split("## Representative batches")[1].split("\n## ")[0]
    header = "| Step-Batch | S_c (reasoning) | best action S_a | Ŝ_a | joint S | passed η | outcome | feedback |"
    assert header in section and "first exploration:" in section and "first multi-batch accept:" in section
    # a fallback with several batches: one row per batch, with the store's numbers
    con = sqlite3.connect(run_dir / "results.sqlite")
    arms = [a for (a,) in con.execute("SELECT name FROM arms ORDER BY position")]
    fallbacks = {}
    for arm in arms:
        row = con.execute(
            "SELECT d.record FROM decisions d JOIN episodes e USING (arm, task, episode, seed) WHERE d.arm=? AND "
            "d.is_decision=1 AND d.mode='fallback' ORDER BY e.video IS NULL, d.episode, d.task, d.seed, d.step LIMIT 1",
            (arm,)).fetchone()
        if row and f"### {arm}, first fallback:" in section:
            fallbacks[arm] = json.loads(row[0])
    arm, rec = next((a, r) for a, r in fallbacks.items() if r["batches"] > 1)
    table = section.split(f"### {arm}, first fallback:")[1].split("###")[0]
    rows = [ln for ln in table.splitlines() if ln.startswith(f"| {rec['step']}-")]
    assert len(rows) == rec["batches"]
    first = [c for c in rec["candidates"] if c["batch"] == 1]
    best = max(first, key=lambda c: c["score"])
    cells = [x.strip() for x in rows[0].strip("|").split("|")]
    assert cells[1] == f"{best['s_c']:.4f}" and cells[4] == f"{best['score']:.4f}" and cells[5] == "no"
    feedback = [f["text"] for f in rec["feedback"] if f["batch"] == 1]
    assert cells[7] == (feedback[0] if feedback else "–")
    assert "executed as the best of all batches" in table
    framed = f"](report_files/batches_{arm}_first_fallback.png)" in section
    assert framed != ("No video of this episode" in table)  # the frame where the episode has a video
    assert "### best_of_n" not in section and "### robomonkey" not in section  # E-TTS arms only


def test_sweep_report_has_a_plot_per_axis(tmp_path):
    out = tmp_path / "sweep"
    rc = main(["run", "sweeps/epsilon", "--out", str(out), "--episodes", "1", "--no-progress",
               "--set", "tasks=[tabletop/0]"])
    assert rc == 0
    md = (out / "report.md").read_text()
    assert "## Parameter sweeps" in md and "etts[epsilon=0.7]" in md
    with Image.open(out / "report_files" / "sweep_etts_epsilon.png") as im:
        assert im.size[0] > 300


def test_report_command_on_a_missing_dir(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nope")]) == 2
    assert "results.sqlite" in capsys.readouterr().err


def test_report_command_rewrites(run_dir, capsys):
    assert main(["report", str(run_dir)]) == 0
    assert "report.html" in capsys.readouterr().out
    md, page = write_report(run_dir, max_videos=0)
    assert "## Rollouts" not in md.read_text()


def test_report_of_a_run_where_every_episode_failed(tmp_path):
    out = tmp_path / "bad"
    rc = main(["run", "tabletop", "--out", str(out), "--episodes", "1", "--no-progress", "--videos", "1",
               "--set", "policy={type: tabletop_buttons_scripted}"])  # a policy for another env: it fails every step
    assert rc == 3  # ran, every episode errored
    md = (out / "report.md").read_text()
    assert "## Errors (4 episodes)" in md and "KeyError" in md
    assert "sr_vs_latency.png" not in md and "No episode finished without an error" in md  # no empty plot
    _Checker().feed((out / "report.html").read_text())


def test_report_and_summary_count_verifier_failures_per_arm_and_component(tmp_path):
    out = tmp_path / "failing"
    rc = main(["run", "tabletop", "--out", str(out), "--episodes", "1", "--no-progress", "--set", "tasks=[tabletop/0]",
               "--set", "verifier={type: fixed, scores: [0.9, null, 0.2]}"])  # every third S_c is no verdict
    assert rc == 0
    from etts.eval.store.reader import read_run

    with read_run(out) as run:
        counts = run.failure_counts()
    assert counts["etts"]["reasoning_verifier"] > 0 and counts["etts"]["action_verifier"] == 0
    summary = (out / "summary.md").read_text()
    assert "verifier failures (R / A / F)" in summary and f"| {counts['etts']['reasoning_verifier']} / 0 / 0 |" in summary
    md = (out / "report.md").read_text()
    assert "### Verifier failures" in md
    row = next(line for line in md.splitlines() if line.startswith("| etts | ") and "reasoning" not in line
               and line.count("|") == 6)
    assert row.split(" | ")[1] == str(counts["etts"]["reasoning_verifier"])


def test_report_says_whether_the_history_window_had_any_effect(run_dir, tmp_path):
    """The History buffer table: on the tabletop oracles (which read no history) K has no effect;
    on the button-sequence judges every arm with a window reads it."""
    md = (run_dir / "report.md").read_text()
    section = md.split("### History buffer", 1)[1].split("\n## ", 1)[0]
    assert "| etts | 3 | 0.0 | no: its verifier and advisor read no history |" in section
    assert "K has no effect on" in section and "wo_history" not in section  # K = 0 arms are not listed
    out = tmp_path / "buttons"
    assert main(["run", "tabletop_buttons", "--out", str(out), "--episodes", "1", "--no-progress",
                 "--arms", "base,etts", "--set", "tasks=[tabletop_buttons/0]"]) == 0
    section = (out / "report.md").read_text().split("### History buffer", 1)[1].split("\n## ", 1)[0]
    assert "| etts | 3 |" in section and "| yes |" in section and "K has no effect" not in section


@pytest.mark.faults
def test_a_full_disk_while_writing_the_report_is_a_message_and_leaves_no_partial_page(tmp_path, capsys, monkeypatch):
    import errno
    from pathlib import Path

    out = tmp_path / "run"
    assert main(["run", "tabletop", "--out", str(out), "--episodes", "1", "--no-progress", "--no-report"]) == 0
    (out / "report.html").write_text("the previous report\n")
    write_text = Path.write_text

    def full(self, data, *args, **kwargs):
        if self.name.endswith("report.html.part"):
            write_text(self, data[: len(data) // 2], *args, **kwargs)
            raise OSError(errno.ENOSPC, "No space left on device")
        return write_text(self, data, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", full)
    assert main(["report", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"the disk holding {out / 'report.html'} is full (No space left on device" in err
    assert (out / "report.html").read_text() == "the previous report\n"  # the old page, whole
    assert not [p for p in out.iterdir() if p.name.endswith(".part")]


def test_stand_in_assets_and_partial_success_are_stated_in_the_report():
    from etts.eval.report.page import render_markdown, stand_in_blocks
    from etts.eval.store.rows import EpisodeRow

    table = {"asset": "scene:bridge_table_1_v1", "stand_in": "a box table, top at 0.87 m"}
    eps = [EpisodeRow("etts", "widowx_spoon_on_towel", k, 0, k == 0, info={"stand_ins": [table], "partial_success": k < 2})
           for k in range(3)]
    md = render_markdown(stand_in_blocks(eps))
    assert "## Stand-in assets" in md and "| scene:bridge_table_1_v1 | a box table, top at 0.87 m | 3 |" in md
    assert "| etts | 2/3 |" in md
    assert stand_in_blocks([EpisodeRow("base", "t", 0, 0, True)]) == []
