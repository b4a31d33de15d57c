"""Damaged stores: a message with the path, what is wrong and the way on, exit 2, no traceback."""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import subprocess
import sys

import pytest

from etts.cli import main

ARGS = ["run", "tabletop", "--episodes", "2", "--no-progress", "--no-report"]


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    out = tmp_path_factory.mktemp("good")
    assert main([*ARGS, "--out", str(out)]) == 0
    return out


def _damage(good, tmp_path, how: str):
    out = tmp_path / how
    shutil.copytree(good, out)
    db = out / "results.sqlite"
    data = db.read_bytes()
    db.write_bytes(data[: len(data) // 3] if how == "truncated" else b"not a database, just text\n" * 200)
    return out


@pytest.mark.parametrize(("how", "what"), [
    ("truncated", "truncated: "),
    ("garbage", "it does not start with the SQLite header"),
])
@pytest.mark.parametrize("command", ["report", "resume"])
def test_a_damaged_store_gives_the_path_what_is_wrong_and_how_to_go_on(good, tmp_path, capsys, how, what, command):
    out = _damage(good, tmp_path, how)
    argv = ["report", str(out)] if command == "report" else [*ARGS, "--out", str(out), "--resume"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{out / 'results.sqlite'} is damaged (" in err and what in err and "another --out" in err
    assert ("etts recover" in err) == (how == "truncated")  # a file that is no database has nothing to copy


def test_no_traceback_from_the_command_line(good, tmp_path):
    out = _damage(good, tmp_path, "truncated")
    r = subprocess.run([sys.executable, "-m", "etts.cli", "report", str(out)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "is damaged" in r.stderr


def test_recover_copies_the_whole_readable_episodes_and_a_resume_completes_the_run(good, tmp_path, capsys):
    out, new = _damage(good, tmp_path, "truncated"), tmp_path / "new"
    assert main(["recover", str(out), str(new)]) == 0
    con = sqlite3.connect(new / "results.sqlite")
    kept = con.execute("SELECT arm, task, episode, steps FROM episodes").fetchall()
    assert 0 < len(kept) < 8
    for arm, task, ep, steps in kept:  # only episodes with every step row
        n = con.execute("SELECT COUNT(*) FROM decisions WHERE arm=? AND task=? AND episode=?", (arm, task, ep))
        assert n.fetchone()[0] == steps
    assert f"{len(kept)} episodes recovered" in capsys.readouterr().out
    assert main([*ARGS, "--out", str(new), "--resume"]) == 0
    assert f"{len(kept)} already in the store, {8 - len(kept)} to run" in capsys.readouterr().err
    ref = sqlite3.connect(good / "results.sqlite")
    q = "SELECT arm, task, episode, success, steps FROM episodes ORDER BY arm, task, episode"
    assert con.execute(q).fetchall() == ref.execute(q).fetchall()


def test_recover_refuses_a_file_with_nothing_readable(good, tmp_path, capsys):
    out = _damage(good, tmp_path, "garbage")
    assert main(["recover", str(out), str(tmp_path / "new")]) == 2
    assert "nothing in" in capsys.readouterr().err and not (tmp_path / "new" / "results.sqlite").exists()


def _copy(good, out) -> None:
    shutil.copytree(good, out, ignore=shutil.ignore_patterns("*-wal", "*-shm"))  # of a reader left open


def _snapshot(out) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(out.iterdir())}


def _overwrite_pages(db, first: int, count: int) -> None:
    import random

    rng = random.Random(0)
    with db.open("r+b") as f:
        f.seek(4096 * first)
        f.write(rng.randbytes(4096 * count))


def _corrupt(out, how: str) -> None:
    db = out / "results.sqlite"
    if how == "pages":
        _overwrite_pages(db, 100, 50)
        return
    sql = {
        "record": "UPDATE decisions SET record='{not json' WHERE rowid<4",
        "null record": "UPDATE decisions SET record='null' WHERE rowid=5",
        "arm config": "UPDATE arms SET config=''",
        "schema version": "UPDATE meta SET value='{bad' WHERE key='schema_version'",
        "plan": "UPDATE meta SET value='5' WHERE key='plan'",
        "steps": "UPDATE episodes SET steps='abc' WHERE rowid=1",
        "step": "UPDATE decisions SET step=1.5 WHERE rowid=7",
    }[how]
    con = sqlite3.connect(db)
    with con:
        con.execute(sql)
    con.close()


@pytest.mark.faults
@pytest.mark.parametrize(("how", "what"), [
    ("pages", "integrity_check: "),
    ("record", "decisions.record is not a JSON object in rows 1, 2, 3"),
    ("null record", "decisions.record is not a JSON object in row 5"),
    ("arm config", "arms.config is not a JSON object in row 1"),
    ("schema version", "meta.value is not JSON in key 'schema_version'"),
    ("plan", "meta.value of key 'plan' is not a JSON object"),
    ("steps", "episodes.steps is not an integer in row 1"),
    ("step", "decisions.step is not an integer in row 7"),
])
def test_damage_the_header_does_not_show_is_refused_before_anything_is_written(good, tmp_path, capsys, how, what):
    out = tmp_path / "d"
    _copy(good, out)
    _corrupt(out, how)
    before = _snapshot(out)
    assert main([*ARGS, "--out", str(out), "--resume", "--episodes", "3"]) == 2
    err = capsys.readouterr().err
    assert f"{out / 'results.sqlite'} is damaged (" in err and what in err and "etts recover" in err
    assert "to run" not in err and "Traceback" not in err
    assert _snapshot(out) == before  # store pages, config.yaml: nothing touched


@pytest.mark.faults
@pytest.mark.parametrize("how", ["record", "null record"])
def test_a_damaged_store_is_refused_by_report_naming_the_row(good, tmp_path, capsys, how):
    out = tmp_path / "d"
    _copy(good, out)
    _corrupt(out, how)
    assert main(["report", str(out)]) == 2
    assert "decisions.record is not a JSON object in row" in capsys.readouterr().err
    assert not (out / "report.html").exists()


@pytest.mark.faults
@pytest.mark.parametrize(("how", "kept"), [("record", 7), ("steps", 7), ("step", 7), ("plan", 8)])
def test_recover_drops_malformed_rows_and_their_episodes_so_the_new_store_reads(good, tmp_path, capsys, how, kept):
    out, new = tmp_path / "d", tmp_path / "new"
    _copy(good, out)
    _corrupt(out, how)  # a row of the first episode (or the run's plan)
    assert main(["recover", str(out), str(new)]) == 0
    assert (f"{kept} episodes recovered, {8 - kept} unreadable, malformed or incomplete dropped;"
            in capsys.readouterr().out)
    assert main(["report", str(new)]) == 0
    assert main([*ARGS, "--out", str(new), "--resume"]) == 0
    assert f"{kept} already in the store, {8 - kept} to run" in capsys.readouterr().err


@pytest.mark.faults
def test_recover_refuses_a_store_truncated_to_its_first_page(good, tmp_path, capsys):
    out, new = tmp_path / "d", tmp_path / "new"
    _copy(good, out)
    db = out / "results.sqlite"
    db.write_bytes(db.read_bytes()[:4096])
    assert main(["recover", str(out), str(new)]) == 2
    err = capsys.readouterr().err
    assert "no episode could be read" in err and "0 episodes recovered" not in err
    assert not (new / "results.sqlite").exists()


def _episodes(db):
    con = sqlite3.connect(db)
    try:
        return con.execute("SELECT arm, task, episode, seed, success, steps, status FROM episodes "
                           "ORDER BY arm, task, episode, seed").fetchall()
    finally:
        con.close()


@pytest.mark.faults
def test_a_full_disk_mid_run_says_so_keeps_the_store_and_a_resume_finishes_it(good, tmp_path, capsys, monkeypatch):
    from etts.eval.store.results import ResultsStore

    write, calls = ResultsStore.write, []

    def fill_the_disk(self, res):  # after three episodes the store may grow no more: SQLITE_FULL
        calls.append(res.key)
        if len(calls) == 4:
            pages = self.conn.execute("PRAGMA page_count").fetchone()[0]
            self.conn.execute(f"PRAGMA max_page_count={pages}")
        write(self, res)

    monkeypatch.setattr(ResultsStore, "write", fill_the_disk)
    out = tmp_path / "full"
    assert main([*ARGS, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    db = out / "results.sqlite"
    assert f"the disk holding {db} is full (database or disk is full" in err and "--resume" in err
    assert "damaged" not in err and "recover" not in err and "Traceback" not in err
    monkeypatch.setattr(ResultsStore, "write", write)
    with ResultsStore(db, readonly=True) as store:  # intact: the full integrity check passes
        assert len(store.finished()) == 3
    assert main([*ARGS, "--out", str(out), "--resume"]) == 0
    assert _episodes(db) == _episodes(good / "results.sqlite")


@pytest.mark.faults
def test_storage_problems_are_named_with_the_path_and_the_fix(tmp_path):
    import errno

    from etts.eval.store.damage import is_damage, storage_problem

    db = tmp_path / "results.sqlite"
    full = sqlite3.OperationalError("database or disk is full")
    assert not is_damage(full) and "is full" in storage_problem(full, db, resume=True)
    assert not is_damage(sqlite3.OperationalError("attempt to write a readonly database"))
    enospc = OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "report.html"))
    assert storage_problem(enospc, db).startswith(f"the disk holding {tmp_path / 'report.html'} is full")
    erofs = OSError(errno.EROFS, "Read-only file system", str(tmp_path / "x"))
    assert storage_problem(erofs, db).startswith(f"cannot write {tmp_path / 'x'} (Read-only file system)")
    assert storage_problem(ValueError("no"), db) is None
    assert storage_problem(sqlite3.DatabaseError("database disk image is malformed"), db) is None


@contextlib.contextmanager
def _read_only(path):
    """`path` read-only: by its permissions, or (as root, whom they do not bind) a read-only bind mount."""
    path.chmod(0o555)
    mounted = False
    try:
        if os.access(path, os.W_OK):
            mount = [["mount", "--bind", str(path), str(path)], ["mount", "-o", "remount,bind,ro", str(path)]]
            for cmd in mount:
                if subprocess.run(cmd, capture_output=True).returncode != 0:
                    if mounted:
                        subprocess.run(["umount", str(path)], capture_output=True)
                    pytest.skip("a read-only directory needs a non-root user or the right to mount")
                mounted = True
        yield
    finally:
        if mounted:
            subprocess.run(["umount", str(path)], check=True)
        path.chmod(0o755)


@pytest.mark.faults
@pytest.mark.parametrize("command", ["report", "run", "recover from", "recover into"])
def test_a_read_only_directory_is_a_message_and_exit_2(good, tmp_path, capsys, command):
    out = tmp_path / "ro"
    _copy(good, out)
    into = tmp_path / "ro_parent"
    into.mkdir()
    argv = {"report": ["report", str(out)], "run": [*ARGS, "--out", str(out), "--resume"],
            "recover from": ["recover", str(out), str(tmp_path / "new")],
            "recover into": ["recover", str(out), str(into / "new")]}[command]
    with _read_only(out if command != "recover into" else into):
        rc = main(argv)
    err = capsys.readouterr().err
    if command == "recover from":  # reading a store where nothing may be written is fine
        assert rc == 0, err
        return
    assert rc == 2 and "cannot write" in err and "is not writable" in err and "damaged" not in err, err
