"""One writer per store: a second is refused with the holder's PID; a killed run's lock is taken over."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from etts.cli import main
from etts.eval.store.lock import StoreLock, StoreLocked
from tests.eval.util import episode_count


def test_a_second_lock_on_the_same_store_is_refused_with_the_holders_pid(tmp_path):
    db = tmp_path / "results.sqlite"
    with StoreLock(db) as first:
        assert first.path.read_text().split()[0] == str(os.getpid())
        with pytest.raises(StoreLocked, match=rf"another etts run \(PID {os.getpid()}\)"):
            StoreLock(db).acquire()
    assert not first.path.exists()  # released: removed
    with StoreLock(db) as again:
        assert again.taken_over is None


def test_two_writers_the_second_is_refused_and_a_killed_writers_lock_is_taken_over(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", "tabletop", "--out", str(out), "--episodes", "100", "--no-progress", "--no-report"]
    db = out / "results.sqlite"
    proc = subprocess.Popen([sys.executable, "-m", "etts.cli", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while episode_count(db) < 2:
            assert proc.poll() is None and time.monotonic() < deadline, "the first run ended or stalled"
            time.sleep(0.05)
        assert main([*args, "--resume"]) == 2
        err = capsys.readouterr().err
        assert f"is being written by another etts run (PID {proc.pid})" in err and f"kill {proc.pid}" in err
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    lock = out / "results.sqlite.lock"
    assert lock.read_text().split()[0] == str(proc.pid)  # left behind by the killed run
    done = episode_count(db)
    assert main([*args, "--resume", "--episodes", "2", "--set", "tasks=[tabletop/0]"]) == 0
    err = capsys.readouterr().err
    assert f"took over the lock of {db} left by PID {proc.pid} (no longer running)" in err
    assert not lock.exists() and episode_count(db) >= done


@pytest.mark.faults
def test_a_lock_file_deleted_while_its_run_goes_on_still_keeps_a_second_writer_out(tmp_path):
    db = tmp_path / "results.sqlite"
    with StoreLock(db) as first:
        first.path.unlink()  # a cleanup script, a hand
        with pytest.raises(StoreLocked, match=rf"another etts run \(PID {os.getpid()}\) whose lock file .* was deleted"):
            StoreLock(db).acquire()
        assert not first.path.exists()  # the refused writer leaves no lock file of its own
    with StoreLock(db):  # released: the next writer gets in
        pass


@pytest.mark.faults
def test_a_lock_path_that_is_a_directory_is_a_message(tmp_path, capsys):
    out = tmp_path / "run"
    (out / "results.sqlite.lock").mkdir(parents=True)
    assert main(["run", "tabletop", "--out", str(out), "--episodes", "1", "--no-progress", "--no-report"]) == 2
    err = capsys.readouterr().err
    assert f"{out / 'results.sqlite.lock'} is a directory where a file belongs" in err and "Traceback" not in err
