"""The HTML report in a real browser (headless Chromium): it loads, its media play, nothing runs off the page.

One run per kind of report: methods and ablations over ten tasks with rollout videos, a parameter
sweep, and a run whose every episode errored (its verifier server is down). Each page is opened
at 1400 px, screenshotted (`ETTS_SCREENSHOT_DIR` keeps the PNGs) and checked in the DOM. Skipped
where Chromium is not installed, except under `ETTS_REQUIRE_BROWSER=1` (CI), where that fails.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from etts.cli import main
from tests.eval import chromium

EXE = chromium.find()
if EXE is None and not chromium.required():
    pytest.skip("chromium is not installed (apt-get install chromium)", allow_module_level=True)

WIDTH = 1400
COMMON = ["--episodes", "1", "--no-progress"]
KINDS = {
    "methods": ["tabletop_table", "--arms", "base,etts,wo_feedback", "--videos", "1", "--set", "env.num_tasks=10"],
    "sweep": ["tabletop", "--episodes", "2", "--set", "tasks=[tabletop/0]",
              "--set", "sweep={strategy.threshold: [0.2, 0.4, 0.6]}"],
    "errors": ["tabletop", "--set", "tasks=[tabletop/0, tabletop/1]", "--set", "verifier.type=vlm",
               "--set", "verifier.backend.type=openai", "--set", "verifier.backend.base_url=http://127.0.0.1:9/v1",
               "--set", "verifier.backend.retries=0"],
}

#: Waits for every video's data, pauses them on a middle frame (a stable screenshot) and measures the page.
MEASURE = """(async () => {
  const vids = [...document.querySelectorAll('video')];
  await Promise.all(vids.map(v => v.readyState >= 2 ? null : new Promise(r => {
    v.addEventListener('loadeddata', r, {once: true}); v.addEventListener('error', r, {once: true}); })));
  await Promise.all(vids.map(v => new Promise(r => {
    v.pause(); v.addEventListener('seeked', r, {once: true}); v.currentTime = v.duration / 2; })));
  await Promise.all([...document.images].map(i => i.decode().catch(() => null)));
  const page = document.documentElement.clientWidth;
  return {
    page, scroll: document.documentElement.scrollWidth,
    images: [...document.images].map(i => ({ok: i.complete && i.naturalWidth > 0, alt: i.alt,
                                           right: i.getBoundingClientRect().right})),
    videos: [...document.querySelectorAll('video')].map(v => ({ready: v.readyState, width: v.videoWidth,
                                                                 error: v.error && v.error.code})),
    tables: [...document.querySelectorAll('table')].map(t => ({width: t.getBoundingClientRect().width,
        right: t.getBoundingClientRect().right, head: t.querySelector('th').textContent})),
    headings: [...document.querySelectorAll('h2, h3')].map(h => h.textContent),
    text: document.body.innerText,
  };
})()"""


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    root = tmp_path_factory.mktemp("reports")
    for kind, args in KINDS.items():
        rc = main(["run", args[0], "--out", str(root / kind), *COMMON, *args[1:]])
        assert rc == (3 if kind == "errors" else 0)
    return root


@pytest.fixture(scope="module")
def browser():
    if EXE is None:
        pytest.fail("ETTS_REQUIRE_BROWSER=1 but chromium is not installed (apt-get install chromium)")
    with chromium.Browser(EXE, width=WIDTH) as b:
        yield b


@pytest.fixture(scope="module")
def pages(reports, browser):
    out = {}
    keep = os.environ.get("ETTS_SCREENSHOT_DIR")
    for kind in KINDS:
        browser.open(reports / kind / "report.html")
        out[kind] = browser.js(MEASURE)
        out[kind]["console"] = browser.console_errors()
        shot = reports / f"{kind}.png"
        browser.screenshot(shot)
        out[kind]["shot"] = shot
        if keep:
            Path(keep).mkdir(parents=True, exist_ok=True)
            shutil.copy(shot, Path(keep) / shot.name)
    return out


@pytest.mark.parametrize("kind", list(KINDS))
def test_the_page_loads_every_image_and_video_without_console_errors(pages, kind):
    p = pages[kind]
    assert p["console"] == []
    assert all(i["ok"] for i in p["images"]), p["images"]
    assert all(v["ready"] >= 2 and v["width"] > 0 and v["error"] is None for v in p["videos"]), p["videos"]
    assert p["shot"].stat().st_size > 10_000  # a screenshot with content, not a blank page


@pytest.mark.parametrize("kind", list(KINDS))
def test_nothing_is_wider_than_the_page_at_1400_px(pages, kind):
    p = pages[kind]
    assert p["scroll"] <= p["page"], "the page scrolls sideways"
    for t in p["tables"]:
        assert t["right"] <= p["page"] and t["width"] <= p["page"], t
    assert all(i["right"] <= p["page"] for i in p["images"])


def test_the_reports_have_what_their_kind_needs(pages):
    methods, sweep, errors = pages["methods"], pages["sweep"], pages["errors"]
    plots = [i["alt"] for i in methods["images"] if not i["alt"].startswith("frame:")]
    frames = [i for i in methods["images"] if i["alt"].startswith("frame:")]
    assert len(methods["videos"]) == 3 and sorted(plots) == ["SR vs latency", "reliability"]
    assert frames and "Representative batches" in methods["text"]  # the paper's batch table, with its frames
    assert "Ablations" in methods["headings"] and "column k is task tabletop/k" in methods["text"]  # 10 short headers
    assert len([i for i in sweep["images"] if not i["alt"].startswith("frame:")]) == 3
    assert "etts: threshold" in sweep["headings"]
    # the tabletop advisor writes free text: no columns about the embedded advisor's phrasing
    assert "templated" not in methods["text"] and "restate the trace" not in methods["text"]
    # every episode errored: no empty plot, the errors listed
    assert errors["images"] == [] and "No episode finished without an error" in errors["text"]
    assert "Errors (2 episodes)" in errors["headings"] and "cannot reach the server" in errors["text"]
