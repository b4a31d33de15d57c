"""The results store: SQLite in WAL mode, one row per episode and one per control step.

An episode's rows are written in one transaction when it ends, so a run killed at any moment
holds only whole episodes, and `--resume` redoes exactly the unfinished ones. A file that is not
a readable SQLite database (truncated, overwritten) raises `StoreError` with what is wrong and
how to go on, never a bare `sqlite3` error.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etts.eval.damage import StoreError, damage_message, is_damage

SCHEMA = """
CREATE TABLE IF NOT EXISTS episodes (
    arm TEXT NOT NULL, task TEXT NOT NULL, episode INTEGER NOT NULL, seed INTEGER NOT NULL,
    success INTEGER, steps INTEGER, status TEXT NOT NULL, wall_s REAL,
    decisions INTEGER, calls TEXT, error TEXT, instruction TEXT, finished_at TEXT DEFAULT CURRENT_TIMESTAMP,
    video TEXT, info TEXT,
    PRIMARY KEY (arm, task, episode, seed)
);
CREATE TABLE IF NOT EXISTS decisions (
    arm TEXT NOT NULL, task TEXT NOT NULL, episode INTEGER NOT NULL, seed INTEGER NOT NULL,
    step INTEGER NOT NULL, is_decision INTEGER NOT NULL, mode TEXT NOT NULL, batches INTEGER,
    total_s REAL, record TEXT NOT NULL,
    PRIMARY KEY (arm, task, episode, seed, step)
);
CREATE TABLE IF NOT EXISTS arms (name TEXT PRIMARY KEY, config TEXT NOT NULL, meta TEXT, position INTEGER,
    config_hash TEXT);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""

# Columns added after the first schema: (table, column, SQL type). Older stores are migrated on open.
_ADDED_COLUMNS = [("episodes", "video", "TEXT"), ("arms", "meta", "TEXT"), ("arms", "position", "INTEGER"),
                  ("arms", "config_hash", "TEXT"),
                  ("episodes", "info", "TEXT")]


@dataclass(frozen=True)
class EpisodeKey:
    arm: str
    task: str
    episode: int
    seed: int


StepRow = tuple[int, int, str, int, float | None, str]
"""(step, is_decision, mode, batches, total seconds, record JSON) — one `decisions` row."""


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
    video: bytes | None = None  # encoded MP4 from the worker; the driver writes it to `video_path`
    video_path: str | None = None  # relative to the run directory
    step_rows: list[StepRow] | None = None  # `decisions` already encoded (see `encode_steps`)
    info: dict[str, Any] | None = None  # the task's `TaskSpec.info` (e.g. LIBERO-Plus perturbation metadata)

    def encode_steps(self) -> None:
        """Encodes `decisions` to store rows and drops the dicts.

        Workers call this so that the JSON encoding runs in parallel and the (serial) driver
        only receives and inserts strings.
        """
        if self.step_rows is None:
            self.step_rows = [
                (d["step"], int(d["is_decision_step"]), d["mode"], d["batches"], d["timings"].get("total"),
                 json.dumps(d))
                for d in self.decisions
            ]
            self.decisions = ()



class ResultsStore:
    """`DIR/results.sqlite`; safe to open from several processes (WAL, busy timeout).

    Args:
        path: the database file.
        readonly: open an existing store without writing to it (no schema, no migration, and
            SQLite's `query_only`), to check it before a run touches it.

    Raises:
        StoreError: the file is not a readable SQLite database.
    """

    def __init__(self, path: str | Path, readonly: bool = False) -> None:
        self.path = Path(path)
        self.readonly = readonly
        if not readonly:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self.conn = sqlite3.connect(self.path, timeout=60.0)
        try:
            if readonly:
                self.conn.execute("PRAGMA query_only=1")
            else:
                self.conn.execute("PRAGMA journal_mode=WAL")
                self.conn.execute("PRAGMA synchronous=NORMAL")
                self.conn.executescript(SCHEMA)
                self._migrate()
            self._probe()
        except sqlite3.DatabaseError as e:
            self.conn.close()
            if not is_damage(e):
                raise
            raise StoreError(damage_message(self.path, e)) from None

    def _probe(self) -> None:
        """Reads the schema and walks the episodes table, so a damaged file fails here, not mid-run."""
        tables = {r[0] for r in self.conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        for table in ("episodes", "arms", "meta"):
            if table in tables:
                self.conn.execute(f"SELECT count(*) FROM {table}").fetchone()

    def _migrate(self) -> None:
        for table, col, sql_type in _ADDED_COLUMNS:
            have = {r[1] for r in self.conn.execute(f"PRAGMA table_info({table})")}
            if col not in have:
                with self.conn:
                    self.conn.execute(f"ALTER TABLE {table} ADD COLUMN {col} {sql_type}")

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def save_arm(self, name: str, config: dict[str, Any], meta: dict[str, Any] | None = None,
                 position: int | None = None) -> None:
        """Records an arm's resolved config, its hash and report metadata (group, family, sweep values)."""
        from etts.eval.binding import config_hash

        with self.conn:
            self.conn.execute(
                "INSERT OR REPLACE INTO arms (name, config, meta, position, config_hash) VALUES (?, ?, ?, ?, ?)",
                (name, json.dumps(config, default=str), json.dumps(meta or {}, default=str), position,
                 config_hash(config)),
            )

    def _tables(self) -> set[str]:
        return {r[0] for r in self.conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}

    def recorded_configs(self) -> dict[str, dict[str, Any]]:
        """arm -> the resolved config recorded for it (empty for a new or read-only empty store)."""
        if "arms" not in self._tables():
            return {}
        return {n: json.loads(c) for n, c in self.conn.execute("SELECT name, config FROM arms")}

    def episode_counts(self) -> dict[str, int]:
        """arm -> episodes recorded (failed ones included)."""
        if "episodes" not in self._tables():
            return {}
        return dict(self.conn.execute("SELECT arm, COUNT(*) FROM episodes GROUP BY arm").fetchall())

    def reset_arm(self, name: str) -> list[str]:
        """Deletes an arm's episodes, step rows and recorded config; returns its episodes' video paths."""
        videos = [v for (v,) in self.conn.execute("SELECT video FROM episodes WHERE arm=? AND video IS NOT NULL",
                                                  (name,))]
        with self.conn:
            for table in ("decisions", "episodes"):
                self.conn.execute(f"DELETE FROM {table} WHERE arm=?", (name,))
            self.conn.execute("DELETE FROM arms WHERE name=?", (name,))
        return videos

    def arms(self) -> list[dict[str, Any]]:
        """Every recorded arm as {name, config, meta}, in plan order."""
        rows = self.conn.execute("SELECT name, config, meta FROM arms ORDER BY position IS NULL, position, rowid")
        return [{"name": n, "config": json.loads(c), "meta": json.loads(m or "{}")} for n, c, m in rows]

    def set_meta(self, key: str, value: Any) -> None:
        with self.conn:
            self.conn.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value, default=str)))

    def get_meta(self, key: str, default: Any = None) -> Any:
        if self.readonly and "meta" not in self._tables():
            return default
        row = self.conn.execute("SELECT value FROM meta WHERE key=?", (key,)).fetchone()
        return json.loads(row[0]) if row else default

    def finished(self, include_errors: bool = True) -> set[EpisodeKey]:
        """Keys of the recorded episodes (without the failed ones when `include_errors` is False)."""
        if self.readonly and "episodes" not in self._tables():
            return set()
        q = "SELECT arm, task, episode, seed FROM episodes" + ("" if include_errors else " WHERE status='ok'")
        return {EpisodeKey(*r) for r in self.conn.execute(q)}

    def write(self, res: EpisodeResult) -> None:
        """Writes an episode and its step rows atomically (replacing a previous attempt)."""
        k = res.key
        with self.conn:
            self.conn.execute(
                "DELETE FROM decisions WHERE arm=? AND task=? AND episode=? AND seed=?",
                (k.arm, k.task, k.episode, k.seed),
            )
            res.encode_steps()
            rows = res.step_rows or []
            self.conn.executemany(
                "INSERT INTO decisions VALUES (?,?,?,?,?,?,?,?,?,?)",
                [(k.arm, k.task, k.episode, k.seed, *row) for row in rows],
            )
            self.conn.execute(
                "INSERT OR REPLACE INTO episodes (arm, task, episode, seed, success, steps, status, wall_s,"
                " decisions, calls, error, instruction, video, info) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (k.arm, k.task, k.episode, k.seed, int(res.success), res.steps, res.status, res.wall_s,
                 sum(row[1] for row in rows), json.dumps(res.calls), res.error,
                 res.instruction, res.video_path, json.dumps(res.info) if res.info else None),
            )

    def episodes(self, arms: Iterable[str] | None = None) -> list[dict[str, Any]]:
        cur = self.conn.execute("SELECT * FROM episodes ORDER BY arm, task, episode")
        cols = [c[0] for c in cur.description]
        rows = [dict(zip(cols, r, strict=True)) for r in cur]
        wanted = set(arms) if arms is not None else None
        return [r for r in rows if wanted is None or r["arm"] in wanted]

    def step_stats(self, arm: str) -> list[tuple[int, float, dict[str, int], dict[str, float]]]:
        """(is_decision, total seconds, calls, timings) of every step of an arm, without candidates."""
        q = ("SELECT is_decision, total_s, json_extract(record, '$.calls'), json_extract(record, '$.timings')"
             " FROM decisions WHERE arm=?")
        return [(int(d), float(t or 0.0), json.loads(c or "{}"), json.loads(tm or "{}"))
                for d, t, c, tm in self.conn.execute(q, (arm,))]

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

    def executed_scores(self) -> list[dict[str, Any]]:
        """S_c, Ŝ_a and S of the executed pair of every decision step, with its episode's outcome."""
        q = """
            SELECT d.arm, d.task, d.episode, d.step, e.success,
                   json_extract(d.record, '$.candidates[' || json_extract(d.record, '$.executed') || '].s_c'),
                   json_extract(d.record, '$.candidates[' || json_extract(d.record, '$.executed') || '].s_a_hat'),
                   json_extract(d.record, '$.candidates[' || json_extract(d.record, '$.executed') || '].score')
            FROM decisions d JOIN episodes e
              ON d.arm = e.arm AND d.task = e.task AND d.episode = e.episode AND d.seed = e.seed
            WHERE d.is_decision = 1 AND e.status = 'ok'"""
        cols = ["arm", "task", "episode", "step", "success", "s_c", "s_a_hat", "score"]
        return [dict(zip(cols, r, strict=True)) for r in self.conn.execute(q)]

    def candidate_labels(self) -> list[dict[str, Any]]:
        """One row per scored reasoning trace with a ground-truth label: (arm, s_c, label)."""
        q = """
            SELECT d.arm, json_extract(r.value, '$.s_c'), json_extract(r.value, '$.label')
            FROM decisions d, json_each(d.record, '$.reasonings') r
            WHERE d.is_decision = 1 AND json_extract(r.value, '$.label') IS NOT NULL
              AND json_extract(r.value, '$.s_c') IS NOT NULL"""
        return [{"arm": a, "s_c": float(s_c), "label": bool(y)} for a, s_c, y in self.conn.execute(q)]

    def episode_records(self, key: EpisodeKey) -> list[dict[str, Any]]:
        """Every step record of one episode, in step order."""
        q = "SELECT record FROM decisions WHERE arm=? AND task=? AND episode=? AND seed=? ORDER BY step"
        return [json.loads(r[0]) for r in self.conn.execute(q, (key.arm, key.task, key.episode, key.seed))]
