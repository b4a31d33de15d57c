"""The local runner: error episodes, resume after kill -9, videos, models shared between arms."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from etts.cli import main
from etts.config import ConfigError
from etts.eval.runner import EpisodeWorker, run_local
from etts.eval.store.reader import read_run
from etts.eval.store.results import ResultsStore
from etts.eval.videos import read_mp4
from etts.policies.tabletop import TabletopScriptedConfig, TabletopScriptedPolicy
from etts.registry import POLICIES
from etts.spec.plan import load_plan
from etts.types import Observation, Prompt, Reasoning
from tests.eval.util import episode_count

BUILDS: list[str] = []
#: Instructions whose episodes crash from step `at_step` on: outside the config, like a server
#: that is down, so that the same config can be resumed once it is "fixed".
CRASH_ON: set[str] = set()


@POLICIES.register("test_flaky")
@dataclass
class FlakyConfig(TabletopScriptedConfig):
    """The scripted tabletop policy, crashing from step `at_step` on tasks whose instruction has
    `fail_on` or is in `CRASH_ON`."""

    fail_on: str = "\x00never"
    at_step: int = 3

    def build(self, **context: Any) -> FlakyPolicy:
        BUILDS.append(self.fail_on)
        return FlakyPolicy(self)


class FlakyPolicy(TabletopScriptedPolicy):
    config: FlakyConfig

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        crash = self.config.fail_on in obs.instruction or obs.instruction in CRASH_ON
        if crash and obs.step >= self.config.at_step:
            raise RuntimeError("simulated model crash")
        return super().sample_reasoning(obs, prompt, n, rng)


def _plan(tmp_path, *sets, episodes=2):
    return load_plan("tabletop", ["policy.type=test_flaky", *sets], episodes=episodes, out=str(tmp_path))


def test_error_episodes_are_recorded_with_traceback_and_the_run_goes_on(tmp_path):
    env_tasks = EpisodeWorker(_plan(tmp_path).arms).tasks("etts")
    bad = env_tasks[1][1]
    plan = _plan(tmp_path)
    CRASH_ON.add(bad.instruction)
    with ResultsStore(tmp_path / "results.sqlite") as store:
        try:
            run_local(plan, store, progress=False)
        finally:
            CRASH_ON.clear()
        eps = read_run(store).episodes()
        errors = [e for e in eps if e.status == "error"]
        assert len(eps) == 8 and {e.task for e in errors} == {bad.name} and len(errors) == 2
        assert all("RuntimeError: simulated model crash" in str(e.error) and "Traceback" in str(e.error) for e in errors)
        assert all(e.error is None and e.steps > 3 for e in eps if e.status == "ok")
        # resume keeps failures; --retry-errors reruns exactly those
        assert run_local(plan, store, resume=True, progress=False) == []
        rerun = run_local(plan, store, resume=True, retry_errors=True, progress=False)
        assert sorted((r.key.task, r.key.episode) for r in rerun) == [(bad.name, 0), (bad.name, 1)]
        assert all(e.status == "ok" for e in read_run(store).episodes()) and len(read_run(store).episodes()) == 8


def test_models_are_built_once_per_worker_and_shared_by_arms(tmp_path):
    BUILDS.clear()
    cfg = tmp_path / "two.yaml"
    cfg.write_text("include: tabletop.yaml\npolicy: {type: test_flaky}\ntasks: [tabletop/0]\n"
                   "arms:\n  - {name: a, set: {strategy.epsilon: 0.0}}\n  - {name: b, set: {strategy.epsilon: 0.3}}\n")
    plan = load_plan(cfg, episodes=3)
    with ResultsStore(tmp_path / "r.sqlite") as store:
        run_local(plan, store, progress=False)
        assert len(read_run(store).episodes()) == 6
    assert len(BUILDS) == 1


def _kill_when(proc: subprocess.Popen, db, at_least: int, timeout: float = 90.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        n = episode_count(db)
        if n >= at_least:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
            return n
        time.sleep(0.02)
    raise AssertionError(f"run ended or stalled before {at_least} episodes (rc={proc.poll()})")


def test_resume_after_kill_9_runs_every_episode_exactly_once(tmp_path):
    out = tmp_path / "killed"
    args = ["run", "tabletop", "--out", str(out), "--episodes", "6", "--no-progress", "--no-report"]
    db = out / "results.sqlite"
    for at_least in (3, 10):  # killed twice, at different points
        extra = ["--resume"] if db.exists() else []
        proc = subprocess.Popen([sys.executable, "-m", "etts.cli", *args, *extra],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _kill_when(proc, db, at_least)
    assert 0 < episode_count(db) < 24
    assert main([*args, "--resume"]) == 0
    ref = tmp_path / "ref"
    assert main(["run", "tabletop", "--out", str(ref), "--episodes", "6", "--no-progress", "--no-report"]) == 0
    con, con_ref = sqlite3.connect(db), sqlite3.connect(ref / "results.sqlite")
    q = "SELECT arm, task, episode, seed, success, steps, status FROM episodes ORDER BY arm, task, episode"
    rows = con.execute(q).fetchall()
    assert len(rows) == 24 and len({r[:4] for r in rows}) == 24
    assert rows == con_ref.execute(q).fetchall()  # same results as an uninterrupted run
    # no partial episodes: every episode has exactly one step row per control step
    per_ep = dict(((a, t, e), n) for a, t, e, n in con.execute(
        "SELECT arm, task, episode, COUNT(*) FROM decisions GROUP BY arm, task, episode"))
    assert all(per_ep[(a, t, e)] == steps for a, t, e, _s, _ok, steps, _st in rows)
    assert con.execute("SELECT COUNT(*) FROM decisions").fetchone()[0] == sum(r[5] for r in rows)


def test_videos_of_the_first_k_episodes(tmp_path):
    plan = load_plan("tabletop", ["tasks=[tabletop/0, tabletop/2]", "videos=1"], episodes=2, out=str(tmp_path))
    with ResultsStore(tmp_path / "results.sqlite") as store:
        run_local(plan, store, progress=False)
        eps = read_run(store).episodes()
    with_video = [e for e in eps if e.video]
    assert sorted((e.task, e.episode) for e in with_video) == [("tabletop/0", 0), ("tabletop/2", 0)]
    for e in with_video:
        frames = read_mp4(tmp_path / str(e.video))
        assert len(frames) == e.steps + 1 and frames[0].shape == (64, 64, 3)
        assert np.ptp(np.asarray(frames[0], dtype=int)) > 50  # a real picture, not a blank frame
    assert not list(tmp_path.rglob("*.part"))
    con = sqlite3.connect(tmp_path / "results.sqlite")
    assert "mp4" not in str(con.execute("SELECT typeof(record) FROM decisions LIMIT 1").fetchone())


def test_store_from_the_first_schema_is_migrated(tmp_path):
    db = tmp_path / "results.sqlite"
    con = sqlite3.connect(db)
    con.executescript(
        "CREATE TABLE episodes (arm TEXT NOT NULL, task TEXT NOT NULL, episode INTEGER NOT NULL, seed INTEGER NOT NULL,"
        " success INTEGER, steps INTEGER, status TEXT NOT NULL, wall_s REAL, decisions INTEGER, calls TEXT, error TEXT,"
        " instruction TEXT, finished_at TEXT DEFAULT CURRENT_TIMESTAMP, PRIMARY KEY (arm, task, episode, seed));"
        "CREATE TABLE arms (name TEXT PRIMARY KEY, config TEXT NOT NULL);"
        "INSERT INTO episodes (arm, task, episode, seed, success, steps, status) VALUES ('etts','tabletop/0',0,42,1,5,'ok');"
    )
    con.commit()
    con.close()
    plan = load_plan("tabletop", ["tasks=[tabletop/0]"], episodes=2)
    with ResultsStore(db) as store:
        done = run_local(plan, store, resume=True, progress=False)
        assert [(r.key.episode) for r in done] == [1]
        assert {e.episode: e.video for e in read_run(store).episodes()} == {0: None, 1: None}
        assert read_run(store).arms()[0].family == "etts"


@pytest.mark.parametrize("flag", ["--resume", "--retry-errors"])
def test_cli_flags_exist(flag, capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    assert flag in capsys.readouterr().out


def test_jobs_run_episode_major_and_skip_done(tmp_path):
    from etts.eval.runner import plan_jobs
    from etts.eval.store.results import EpisodeKey

    plan = load_plan("tabletop_table", ["tasks=[tabletop/0, tabletop/1]"], episodes=2)
    worker = EpisodeWorker(plan.arms)
    done = {EpisodeKey("base", "tabletop/0", 0, 42)}
    jobs = plan_jobs(plan, worker.tasks, done)
    assert len(jobs) == 10 * 2 * 2 - 1
    assert [j.episode for j in jobs[:19]] == [0] * 19 and jobs[0].arm == "best_of_n"
    assert [(j.arm, j.spec.name) for j in jobs[9:11]] == [("base", "tabletop/1"), ("best_of_n", "tabletop/1")]


def test_first_episode_offsets_the_init_states_and_the_videos_follow(tmp_path):
    from etts.eval.runner import plan_jobs

    plan = load_plan("tabletop_table", ["tasks=[tabletop/0]", "first_episode=40", "videos=1"], episodes=2)
    jobs = plan_jobs(plan, EpisodeWorker(plan.arms).tasks, set())
    assert sorted({j.episode for j in jobs}) == [40, 41]
    assert {j.episode for j in jobs if j.record_video} == {40}
    with pytest.raises(ConfigError, match="first_episode"):
        load_plan("tabletop_table", ["first_episode=-1"])


def test_a_set_that_an_arms_presets_replace_is_reported_with_those_arms(capsys):
    from etts.spec.plan import shadowed_warnings

    plan = load_plan("default", ["strategy.threshold=0.8", "first_episode=3"])
    assert plan.shadowed == {"strategy.threshold": list(plan.arms)} and len(plan.arms) == 6
    assert "does not reach any arm" in shadowed_warnings(plan)[0]
    assert load_plan("default", ["all_arms.max_steps=100", "first_episode=3"]).shadowed == {}
    assert main(["config", "default", "--set", "strategy.threshold=0.8"]) == 0
    assert "etts: warning: --set strategy.threshold does not reach any arm" in capsys.readouterr().err


def test_progress_line_shows_running_success_per_arm():
    from etts.eval.progress import Progress
    from etts.eval.store.results import EpisodeKey, EpisodeResult

    p = Progress(3, ["base", "etts"], enabled=False)
    for arm, ok in (("etts", True), ("base", False), ("etts", False)):
        p.update(EpisodeResult(EpisodeKey(arm, "t", 0, 1), ok, 5, "ok", 0.1, {}))
    assert p.status() == "SR  base 0/1  etts 1/2"


def test_a_run_whose_episodes_all_errored_exits_3_and_says_how_many_and_where(tmp_path, capsys):
    args = ["run", "tabletop", "--out", str(tmp_path), "--episodes", "1", "--no-progress",
            "--set", "policy.type=test_flaky", "--set", "policy.fail_on=", "--set", "policy.at_step=0"]
    assert main(args) == 3
    err = capsys.readouterr().err
    assert "etts: 4 of 4 episodes errored (etts 4)" in err and "rerun them with --resume --retry-errors" in err
    assert f"the Errors section of {tmp_path / 'report.md'}" in err and "(exit code 3)" in err
    assert "## Errors (4 episodes)" in (tmp_path / "report.md").read_text()
    assert main([*args, "--resume"]) == 3  # still errored: a resume that runs nothing says so too


def test_off_a_terminal_progress_is_plain_lines_after_the_size_of_the_run(tmp_path, capsys):
    assert main(["run", "tabletop_table", "--out", str(tmp_path), "--episodes", "1", "--no-report",
                 "--set", "tasks=[tabletop/0, tabletop/1]", "--arms", "base,etts"]) == 0
    err = capsys.readouterr().err
    assert "\x1b[" not in err and "\r" not in err  # no cursor codes in a log
    lines = [ln for ln in err.splitlines() if ln.startswith("etts: ")]
    assert lines[0] == "etts: tabletop_table: 2 arms × 2 tasks × 1 episode = 4 episodes; 0 already in the store, 4 to run"
    assert lines[1].startswith("etts: 1/4 episodes (25%), ") and " left, 0 errors | SR  " in lines[1]
    assert lines[-1].startswith("etts: 4/4 episodes (100%), ")


def test_plain_progress_prints_every_interval_with_the_remaining_time():
    import contextlib
    import io

    from etts.eval.progress import Progress
    from etts.eval.store.results import EpisodeKey, EpisodeResult

    buf = io.StringIO()
    with contextlib.redirect_stderr(buf), Progress(3, ["a"], plain=True, interval=0.0) as p:
        for ep in range(3):
            p.update(EpisodeResult(EpisodeKey("a", "t", ep, 1), ep != 1, 5, "ok" if ep else "error", 0.1, {}))
    lines = buf.getvalue().splitlines()
    assert len(lines) == 4 and "1 errors" in lines[0] and " left," in lines[1] and " left," not in lines[2]
    assert lines[-1].endswith("SR  a 1/3")
