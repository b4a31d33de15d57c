"""The results store: SQLite in WAL mode, one row per episode and one per control step.

An episode's rows are written in one transaction when it ends, so a run killed at any moment
holds only whole episodes, and `--resume` redoes exactly the unfinished ones. The store carries a
schema version (`SCHEMA_VERSION`; read it with `etts.eval.store.reader.read_run`). A file that is not
a readable SQLite database (truncated, overwritten) raises `StoreError` with what is wrong and
how to go on, never a bare `sqlite3` error.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etts.eval.store.damage import (
    StoreError,
    damage_message,
    integrity_message,
    integrity_problems,
    is_damage,
    read_only_place,
)
from etts.eval.store.episode_config import config_hash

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

#: The layout of the store and of its step records (`meta.schema_version`). 1: stores written before
#: the store carried a version; 2: candidates carry `s_c_ok` / `s_a_ok` (+ notes), episodes an `info`. A writer migrates
#: a version-1 store on open (the new fields read as ok); a newer version than this is refused.
SCHEMA_VERSION = 2
VERSION_KEY = "schema_version"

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


EncodedStep = tuple[int, int, str, int, float | None, str]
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
    step_rows: list[EncodedStep] | None = None  # `decisions` already encoded (see `encode_steps`)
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



def _connect(path: Path, readonly: bool) -> sqlite3.Connection:
    if readonly and read_only_place(path):
        return sqlite3.connect(path.resolve().as_uri() + "?immutable=1", uri=True, timeout=60.0)
    return sqlite3.connect(path, timeout=60.0)


class ResultsStore:
    """`DIR/results.sqlite`; safe to open from several processes (WAL, busy timeout).

    Args:
        path: the database file.
        readonly: open an existing store without writing to it (no schema, no migration, and
            SQLite's `query_only`) after SQLite's full integrity check and a parse of every JSON
            column (`etts.eval.store.damage.integrity_problems`), to check it before a run touches it.

    Raises:
        StoreError: the file is not a readable SQLite database, or (read-only) it is damaged.
    """

    def __init__(self, path: str | Path, readonly: bool = False) -> None:
        self.path = Path(path)
        self.readonly = readonly
        if not readonly:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self.conn = _connect(self.path, readonly)
        try:
            if readonly:
                self.conn.execute("PRAGMA query_only=1")
            else:
                self.conn.execute("PRAGMA journal_mode=WAL")
                self.conn.execute("PRAGMA synchronous=NORMAL")
                self.conn.executescript(SCHEMA)
                self._migrate()
            self._probe()
            if readonly:
                self.verify()
            self.schema_version = self._check_schema()
        except StoreError:
            self.conn.close()
            raise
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

    def verify(self) -> None:
        """Raises `StoreError` if SQLite's full integrity check or a parse of a JSON column finds damage."""
        if problems := integrity_problems(self.conn):
            raise StoreError(integrity_message(self.path, problems))

    def _check_schema(self) -> int:
        """The store's schema version (1 when unversioned); a writer stamps the current one."""
        raw = self.get_meta(VERSION_KEY)
        version = 1 if raw is None else raw
        if not isinstance(version, int) or isinstance(version, bool) or version < 1:
            raise StoreError(f"{self.path}: schema version {raw!r} is not a version this etts knows "
                             f"(it reads versions 1 to {SCHEMA_VERSION})")
        if version > SCHEMA_VERSION:
            raise StoreError(f"{self.path} has results-store schema version {version}, newer than this etts "
                             f"reads (versions 1 to {SCHEMA_VERSION}): upgrade etts to read it")
        if not self.readonly and version < SCHEMA_VERSION:
            self.set_meta(VERSION_KEY, SCHEMA_VERSION)  # 1 -> 2: additive (columns above, record fields default ok)
            version = SCHEMA_VERSION
        return version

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
