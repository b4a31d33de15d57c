"""The run reader: typed rows from a current store, an old (version 1) store, and a refused newer one."""

from __future__ import annotations

import json
import sqlite3

import pytest

from etts.eval.report.metrics import summarize_store
from etts.eval.store.damage import StoreError
from etts.eval.store.reader import read_run
from etts.eval.store.results import SCHEMA_VERSION, VERSION_KEY, ResultsStore
from etts.eval.store.rows import CandidateRow, EpisodeRow, StepRow
from etts.spec.plan import load_plan

# The store as written before it carried a schema version: no `video` column, arms without meta,
# position or hash, candidates without ok flags and the reasoning text per candidate.
OLD_SCHEMA = """
CREATE TABLE episodes (
    arm TEXT NOT NULL, task TEXT NOT NULL, episode INTEGER NOT NULL, seed INTEGER NOT NULL,
    success INTEGER, steps INTEGER, status TEXT NOT NULL, wall_s REAL,
    decisions INTEGER, calls TEXT, error TEXT, instruction TEXT, finished_at TEXT DEFAULT CURRENT_TIMESTAMP,
    PRIMARY KEY (arm, task, episode, seed)
);
CREATE TABLE decisions (
    arm TEXT NOT NULL, task TEXT NOT NULL, episode INTEGER NOT NULL, seed INTEGER NOT NULL,
    step INTEGER NOT NULL, is_decision INTEGER NOT NULL, mode TEXT NOT NULL, batches INTEGER,
    total_s REAL, record TEXT NOT NULL,
    PRIMARY KEY (arm, task, episode, seed, step)
);
CREATE TABLE arms (name TEXT PRIMARY KEY, config TEXT NOT NULL);
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


def _old_store(path):
    con = sqlite3.connect(path)
    con.executescript(OLD_SCHEMA)
    record = {"step": 0, "is_decision_step": True, "mode": "greedy", "executed": 1, "batches": 1,
              "candidates": [{"batch": 1, "index": 0, "reasoning": "go left", "action": [0.0], "s_c": 0.2,
                              "s_a": None, "s_a_hat": None, "score": 0.2},
                             {"batch": 1, "index": 1, "reasoning": "go right", "action": [1.0], "s_c": 0.9,
                              "s_a": None, "s_a_hat": None, "score": 0.9}],
              "feedback": [], "calls": {"reasoning_samples": 2}, "timings": {"total": 0.5}}
    with con:
        con.execute("INSERT INTO arms VALUES (?, ?)", ("etts", json.dumps({"strategy": {"type": "etts"}})))
        for ep, ok in ((0, 1), (1, 0)):
            con.execute("INSERT INTO episodes (arm, task, episode, seed, success, steps, status, wall_s, decisions, calls,"
                        " error, instruction) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                        ("etts", "t/0", ep, 7, ok, 3, "ok", 1.5, 1, "{}", None, "do it"))
            con.execute("INSERT INTO decisions VALUES (?,?,?,?,?,?,?,?,?,?)",
                        ("etts", "t/0", ep, 7, 0, 1, "greedy", 1, 0.5, json.dumps(record)))
    con.close()


def test_a_current_store_reads_as_typed_rows(tmp_path):
    plan = load_plan("tabletop", ["tasks=[tabletop/0]", "verifier={type: fixed, scores: [0.9, null]}"],
                     episodes=1)
    from etts.eval.runner import run_local

    with ResultsStore(tmp_path / "results.sqlite") as store:
        run_local(plan, store, progress=False)
    with read_run(tmp_path) as run:
        assert run.version == SCHEMA_VERSION
        (ep,) = [e for e in run.episodes() if e.arm == "etts"]
        assert isinstance(ep, EpisodeRow) and ep.ok and ep.steps > 0 and ep.instruction
        steps = run.episode_steps(ep.key)
        assert [s.step for s in steps] == list(range(len(steps))) and all(isinstance(s, StepRow) for s in steps)
        decision = next(s for s in steps if s.is_decision)
        assert all(isinstance(c, CandidateRow) for c in decision.candidates)
        assert decision.reasoning_text(decision.executed) == decision.reasonings[
            decision.candidates[decision.executed].reasoning_id].text
        # the fixed verifier's null (NaN) every other trace: a failure in the record, per candidate, with its note
        failed = [c for s in run.steps("etts") for c in s.candidates if not c.s_c_ok]
        assert failed and all(c.s_c == 0.0 and c.s_c_note.startswith("non-finite") for c in failed)
        assert run.failure_counts()["etts"]["reasoning_verifier"] == sum(s.failures()["reasoning_verifier"]
                                                                       for s in run.steps("etts", decisions_only=False))
        assert [a.name for a in run.arms()] == list(plan.arms)


def test_an_old_store_reads_and_a_writer_migrates_it(tmp_path):
    db = tmp_path / "results.sqlite"
    _old_store(db)
    with read_run(tmp_path) as run:  # read-only: read as version 1, the missing fields at their defaults
        assert run.version == 1
        eps = run.episodes()
        assert [(e.episode, e.success, e.video) for e in eps] == [(0, True, None), (1, False, None)]
        (step, _) = run.steps()
        assert step.candidates[1].s_c_ok and step.reasoning_text(1) == "go right"
        assert run.failure_counts() == {"etts": {"reasoning_verifier": 0, "action_verifier": 0, "feedback": 0}}
        (s,) = summarize_store(run)
        assert (s.arm, s.successes, s.episodes, s.modes) == ("etts", 1, 2, {"greedy": 2})
    assert sqlite3.connect(db).execute("SELECT value FROM meta WHERE key=?", (VERSION_KEY,)).fetchone() is None
    with ResultsStore(db) as store:  # a writer migrates: new columns, and the version stamped
        assert store.schema_version == SCHEMA_VERSION
        assert "video" in {r[1] for r in store.conn.execute("PRAGMA table_info(episodes)")}
    with read_run(db) as run:
        assert run.version == SCHEMA_VERSION and len(run.episodes()) == 2


def test_a_newer_store_is_refused_with_its_version(tmp_path):
    db = tmp_path / "results.sqlite"
    with ResultsStore(db) as store:
        store.set_meta(VERSION_KEY, SCHEMA_VERSION + 1)
    for opener in (lambda: read_run(tmp_path), lambda: ResultsStore(db)):
        with pytest.raises(StoreError, match=f"schema version {SCHEMA_VERSION + 1}.*versions 1 to {SCHEMA_VERSION}"):
            opener()
    with ResultsStore(tmp_path / "b.sqlite") as store:
        store.set_meta(VERSION_KEY, "two")
    with pytest.raises(StoreError, match="schema version 'two' is not a version"):
        read_run(tmp_path / "b.sqlite")


def test_read_run_of_a_missing_dir(tmp_path):
    with pytest.raises(FileNotFoundError, match="results.sqlite not found"):
        read_run(tmp_path / "nothing")


def test_etts_report_refuses_a_newer_store_with_a_message(tmp_path, capsys):
    from etts.cli import main

    with ResultsStore(tmp_path / "results.sqlite") as store:
        store.set_meta(VERSION_KEY, SCHEMA_VERSION + 5)
    assert main(["report", str(tmp_path)]) == 2
    assert f"schema version {SCHEMA_VERSION + 5}, newer than this etts reads" in capsys.readouterr().err


def _downgrade_to_v1(db) -> None:
    """Rewrites a current store into the version-1 layout: no added columns, no version, no ok flags."""
    con = sqlite3.connect(db)
    with con:
        for table, col in (("episodes", "video"), ("episodes", "info"), ("arms", "meta"), ("arms", "position"),
                           ("arms", "config_hash")):
            con.execute(f"ALTER TABLE {table} DROP COLUMN {col}")
        con.execute("DELETE FROM meta WHERE key=?", (VERSION_KEY,))
        for rowid, rec in con.execute("SELECT rowid, record FROM decisions").fetchall():
            d = json.loads(rec)
            for c in d.get("candidates", []):
                for k in [k for k in c if k.endswith("_ok") or k.endswith("_note")]:
                    del c[k]
            con.execute("UPDATE decisions SET record=? WHERE rowid=?", (json.dumps(d), rowid))
    con.close()


@pytest.mark.faults
def test_etts_report_reads_a_version_1_store_without_changing_it(tmp_path, capsys):
    from etts.cli import main

    out = tmp_path / "run"
    assert main(["run", "tabletop", "--episodes", "1", "--out", str(out), "--no-report", "--no-progress"]) == 0
    db = out / "results.sqlite"
    _downgrade_to_v1(db)
    before = db.read_bytes()
    assert main(["report", str(out)]) == 0, capsys.readouterr().err
    assert "etts" in (out / "report.md").read_text() and db.read_bytes() == before
    capsys.readouterr()
    assert main(["run", "tabletop", "--episodes", "1", "--out", str(out), "--no-report", "--no-progress",
                 "--resume"]) == 0  # a writer migrates it
    assert "0 to run" in capsys.readouterr().err
    with read_run(out) as run:
        assert run.version == SCHEMA_VERSION


def test_the_store_package_gives_the_reader_and_the_store_by_their_documented_names(tmp_path):
    import etts.eval.store as store

    assert store.read_run is read_run and store.ResultsStore is ResultsStore and store.StoreError is StoreError
    assert store.SCHEMA_VERSION == SCHEMA_VERSION
    with store.ResultsStore(tmp_path / "results.sqlite") as db:
        db.write(store.EpisodeResult(store.EpisodeKey("a", "t", 0, 1), True, 3, "ok", 0.1, {}))
    with store.read_run(tmp_path) as run:
        assert [e.key.arm for e in run.episodes()] == ["a"]
