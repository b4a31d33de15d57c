"""One writer per results store: `DIR/results.sqlite.lock`, an exclusive `flock` holding the writer's PID.

The kernel drops a `flock` when its process ends, however it ends, so a lock file left by a run
that was killed (`kill -9`, out of memory, a power cut) is stale the moment its process is gone:
the next run takes it over and says whose it was. A run that holds the lock makes a second
writer fail at once with the holder's PID, instead of both running every episode.

The writer also holds a `flock` on the store's directory, which no one deletes by mistake: a
lock file removed while its run goes on (a cleanup script, a hand) still keeps a second writer out.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import time
from pathlib import Path


class StoreLocked(RuntimeError):
    """Another live process writes this store."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _holder(text: str) -> tuple[int | None, str]:
    """(PID, host) written in a lock file (None when unreadable)."""
    parts = text.split()
    try:
        return int(parts[0]), (parts[1] if len(parts) > 1 else "")
    except (IndexError, ValueError):
        return None, ""


def _flock_holder(st: os.stat_result) -> int | None:
    """The PID holding a `flock` on the file `st` describes (Linux's /proc/locks), else None."""
    where = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    try:
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        parts = line.split()
        if len(parts) > 5 and parts[1] == "FLOCK" and parts[5] == where:
            with contextlib.suppress(ValueError):
                return int(parts[4])
    return None


class StoreLock:
    """The write lock of the store at `db` (held from `acquire` to `release`).

    Attributes:
        path: the lock file, `<db>.lock`.
        taken_over: the PID of a killed run whose stale lock this one took over, else None.
    """

    def __init__(self, db: str | Path) -> None:
        self.db = Path(db)
        self.path = self.db.with_name(self.db.name + ".lock")
        self.taken_over: int | None = None
        self._fd: int | None = None
        self._dir_fd: int | None = None

    def acquire(self) -> StoreLock:
        """Takes the lock, or raises `StoreLocked` naming the PID that holds it."""
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid, host = _holder(os.pread(fd, 256, 0).decode(errors="replace"))
                os.close(fd)
                who = f"PID {pid}" + (f" on {host}" if host and host != socket.gethostname() else "") if pid else "another process"
                raise StoreLocked(
                    f"{self.db} is being written by another etts run ({who}); wait for it to end, or stop it "
                    f"(kill {pid if pid else '<PID>'}) and pass --resume, or choose another --out") from None
            try:  # the holder may have removed the file between our open and flock: lock the file that is there
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            break
        try:
            self._dir_fd = self._lock_dir()
        except StoreLocked:
            if os.fstat(fd).st_size == 0:  # the file this call created in place of a deleted one
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self.path)
            os.close(fd)
            raise
        pid, _host = _holder(os.pread(fd, 256, 0).decode(errors="replace"))
        if pid is not None and pid != os.getpid():
            self.taken_over = pid
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {socket.gethostname()} {time.strftime('%Y-%m-%dT%H:%M:%S')}\n".encode(), 0)
        self._fd = fd
        return self

    def _lock_dir(self) -> int:
        """Takes the `flock` of the store's directory; raises `StoreLocked` while another writer holds it."""
        fd = os.open(self.db.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _flock_holder(os.fstat(fd))
            os.close(fd)
            who = f"PID {pid}" if pid else "another process"
            raise StoreLocked(
                f"{self.db} is being written by another etts run ({who}) whose lock file {self.path} was "
                f"deleted; wait for it to end, or stop it (kill {pid if pid else '<PID>'}) and pass --resume, "
                "or choose another --out") from None
        return fd

    def stale_note(self) -> str | None:
        """A line for the console when this lock was taken over from a killed run."""
        if self.taken_over is None:
            return None
        state = "still running but not holding it" if _pid_alive(self.taken_over) else "no longer running"
        return f"took over the lock of {self.db} left by PID {self.taken_over} ({state})"

    def release(self) -> None:
        """Removes the lock file and drops the lock (idempotent)."""
        if self._fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        os.close(self._fd)
        self._fd = None
        if self._dir_fd is not None:
            os.close(self._dir_fd)
            self._dir_fd = None

    def __enter__(self) -> StoreLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
