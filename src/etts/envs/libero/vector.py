"""A vector of env worker processes: one env per process, driven in lockstep or by `map`.

Works for any registered env config (it only calls `config.build()` in the worker). Workers are
started with the `spawn` method: each owns its own GL context, which `fork` would not give safely.
Rendering threads are pinned to one per worker (`LP_NUM_THREADS=1`) so that N workers on N cores do
not oversubscribe them.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any

import numpy as np

from etts.types import Observation, StepResult, TaskSpec

WORKER_ENV = {"LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS", "1"), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def _worker(conn: Any, config: Any, env_vars: Mapping[str, str]) -> None:
    os.environ.update(env_vars)
    env = None
    try:
        env = config.build()
        conn.send(("ok", None))
        while True:
            cmd, payload = conn.recv()
            if cmd == "close":
                break
            try:
                if cmd == "reset":
                    out: Any = env.reset(*payload)
                elif cmd == "step":
                    out = env.step(payload)
                elif cmd == "tasks":
                    out = env.tasks()
                elif cmd == "call":
                    fn, args = payload
                    out = fn(env, *args)
                else:
                    raise ValueError(f"unknown command {cmd!r}")
                conn.send(("ok", out))
            except Exception as e:
                conn.send(("error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}"))
    except Exception as e:
        conn.send(("error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}"))
    finally:
        if env is not None:
            env.close()
        conn.close()


class WorkerError(RuntimeError):
    """An exception raised inside a worker; the message carries the worker's traceback."""


class EnvVector:
    """N env processes built from one config.

    Args:
        config: an `EnvConfig` (picklable); each worker calls `config.build()`.
        workers: number of processes (default: one per CPU core).
        env_vars: extra environment variables for the workers.
    """

    def __init__(self, config: Any, workers: int | None = None, env_vars: Mapping[str, str] | None = None) -> None:
        n = workers or os.cpu_count() or 1
        ctx = mp.get_context("spawn")
        self._conns, self._procs = [], []
        vars_ = {**WORKER_ENV, **(env_vars or {})}
        for _ in range(n):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(child, config, vars_), daemon=True)
            p.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(p)
        for i in range(n):
            self._recv(i)

    def __len__(self) -> int:
        return len(self._conns)

    def __enter__(self) -> EnvVector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _recv(self, i: int) -> Any:
        try:
            status, out = self._conns[i].recv()
        except EOFError:
            raise WorkerError(f"env worker {i} died (exit code {self._procs[i].exitcode})") from None
        if status == "error":
            raise WorkerError(f"env worker {i}: {out}")
        return out

    def tasks(self) -> list[TaskSpec]:
        self._conns[0].send(("tasks", None))
        return self._recv(0)

    def reset(self, requests: Mapping[int, tuple[str, int, int]]) -> dict[int, Observation]:
        """Resets worker i to (task, episode, seed) for each entry, in parallel."""
        for i, req in requests.items():
            self._conns[i].send(("reset", tuple(req)))
        return {i: self._recv(i) for i in requests}

    def step(self, actions: Mapping[int, np.ndarray]) -> dict[int, StepResult]:
        """Steps worker i with its action for each entry, in parallel."""
        for i, a in actions.items():
            self._conns[i].send(("step", np.asarray(a)))
        return {i: self._recv(i) for i in actions}

    def map(self, fn: Callable[..., Any], items: Iterable[tuple[Any, ...]]) -> Iterator[tuple[int, Any]]:
        """Runs `fn(env, *item)` for every item over all workers; yields (item index, result) as done."""
        from multiprocessing.connection import wait

        queue = list(enumerate(items))[::-1]
        busy: dict[int, int] = {}
        for i in range(len(self)):
            if queue:
                k, item = queue.pop()
                self._conns[i].send(("call", (fn, tuple(item))))
                busy[i] = k
        while busy:
            ready = wait([self._conns[i] for i in busy])
            for conn in ready:
                i = self._conns.index(conn)  # type: ignore[arg-type]
                k = busy.pop(i)
                out = self._recv(i)
                if queue:
                    nk, item = queue.pop()
                    self._conns[i].send(("call", (fn, tuple(item))))
                    busy[i] = nk
                yield k, out

    def close(self) -> None:
        for conn in self._conns:
            with contextlib.suppress(BrokenPipeError, OSError):
                conn.send(("close", None))
        for p in self._procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
        self._conns, self._procs = [], []
