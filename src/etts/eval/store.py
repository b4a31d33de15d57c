"""The results store: SQLite in WAL mode, one row per episode and one per control step.

An episode's rows are written in one transaction when it ends, so a run killed at any moment
holds only whole episodes, and `--resume` redoes exactly the unfinished ones.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SCHEMA = """
CREATE TABLE IF NOT EXISTS episodes (
    arm TEXT NOT NULL, task TEXT NOT NULL, episode INTEGER NOT NULL, seed INTEGER NOT NULL,
    success INTEGER, steps INTEGER, status TEXT NOT NULL, wall_s REAL,
    decisions INTEGER, calls TEXT, error TEXT, instruction TEXT, finished_at TEXT DEFAULT CURRENT_TIMESTAMP,
    PRIMARY KEY (arm, task, episode, seed)
);
CREATE TABLE IF NOT EXISTS decisions (
    arm TEXT NOT NULL, task TEXT NOT NULL, episode INTEGER NOT NULL, seed INTEGER NOT NULL,
    step INTEGER NOT NULL, is_decision INTEGER NOT NULL, mode TEXT NOT NULL, batches INTEGER,
    total_s REAL, record TEXT NOT NULL,
    PRIMARY KEY (arm, task, episode, seed, step)
);
CREATE TABLE IF NOT EXISTS arms (name TEXT PRIMARY KEY, config TEXT NOT NULL);
"""


@dataclass(frozen=True)
class EpisodeKey:
    arm: str
    task: str
    episode: int
    seed: int


@dataclass
class EpisodeResult:
    """One finished (or failed) episode."""

    key: EpisodeKey
    success: bool
    steps: int
    status: str  # "ok" | "error"
    wall_s: float
    calls: dict[str, int]
    instruction: str = ""
    error: str | None = None
    decisions: Sequence[dict[str, Any]] = ()


class ResultsStore:
    """`DIR/results.sqlite`; safe to open from several processes (WAL, busy timeout)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.conn = sqlite3.connect(self.path, timeout=60.0)
        self.conn.execute("PRAGMA journal_mode=WAL")
        self.conn.execute("PRAGMA synchronous=NORMAL")
        self.conn.executescript(SCHEMA)

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def save_arm(self, name: str, config: dict[str, Any]) -> None:
        with self.conn:
            self.conn.execute("INSERT OR REPLACE INTO arms VALUES (?, ?)", (name, json.dumps(config, default=str)))

    def finished(self) -> set[EpisodeKey]:
        rows = self.conn.execute("SELECT arm, task, episode, seed FROM episodes")
        return {EpisodeKey(*r) for r in rows}

    def write(self, res: EpisodeResult) -> None:
        """Writes an episode and its step rows atomically (replacing a previous attempt)."""
        k = res.key
        with self.conn:
            self.conn.execute(
                "DELETE FROM decisions WHERE arm=? AND task=? AND episode=? AND seed=?",
                (k.arm, k.task, k.episode, k.seed),
            )
            self.conn.executemany(
                "INSERT INTO decisions VALUES (?,?,?,?,?,?,?,?,?,?)",
                [
                    (k.arm, k.task, k.episode, k.seed, d["step"], int(d["is_decision_step"]), d["mode"],
                     d["batches"], d["timings"].get("total"), json.dumps(d))
                    for d in res.decisions
                ],
            )
            self.conn.execute(
                "INSERT OR REPLACE INTO episodes (arm, task, episode, seed, success, steps, status, wall_s,"
                " decisions, calls, error, instruction) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                (k.arm, k.task, k.episode, k.seed, int(res.success), res.steps, res.status, res.wall_s,
                 sum(1 for d in res.decisions if d["is_decision_step"]), json.dumps(res.calls), res.error,
                 res.instruction),
            )

    def episodes(self, arms: Iterable[str] | None = None) -> list[dict[str, Any]]:
        cur = self.conn.execute("SELECT * FROM episodes ORDER BY arm, task, episode")
        cols = [c[0] for c in cur.description]
        rows = [dict(zip(cols, r, strict=True)) for r in cur]
        wanted = set(arms) if arms is not None else None
        return [r for r in rows if wanted is None or r["arm"] in wanted]

    def decision_rows(self, arm: str | None = None, decisions_only: bool = True) -> list[dict[str, Any]]:
        q = "SELECT arm, task, episode, seed, step, record FROM decisions"
        conds, args = [], []
        if decisions_only:
            conds.append("is_decision=1")
        if arm is not None:
            conds.append("arm=?")
            args.append(arm)
        if conds:
            q += " WHERE " + " AND ".join(conds)
        out = []
        for a, t, e, s, _step, rec in self.conn.execute(q, args):
            d = json.loads(rec)
            d.update(arm=a, task=t, episode=e, seed=s)
            out.append(d)
        return out
