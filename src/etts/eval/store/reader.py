"""`read_run(DIR)`: the one reader of a results store, returning typed rows (`etts.eval.store.rows`).

Metrics, report, diagnostics, tables, batch tables, paired comparisons and videos read a run
only through `Run`; the SQL and the JSON layout of the store stay here and in `rows.py`. A store
of schema version 1 (written before the store carried a version) reads as is: the fields it
lacks are their defaults. A store newer than this code is refused with a message naming both
versions (`etts.eval.store.results.ResultsStore`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from etts.eval.store.results import EpisodeKey, ResultsStore
from etts.eval.store.rows import ArmRow, EpisodeRow, ExecutedScore, LabelledScore, StepRow, StepStat

COMPONENTS_CHECKED = ("reasoning_verifier", "action_verifier", "feedback")


class Run:
    """A run's record, read from its results store.

    Args:
        store: an open store (the caller closes it), as `read_run` opens one.
    """

    def __init__(self, store: ResultsStore) -> None:
        self.store = store
        self.conn = store.conn
        self.version = store.schema_version
        self._tables = {r[0] for r in self.conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}

    def close(self) -> None:
        self.store.close()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _has(self, table: str) -> bool:
        return table in self._tables

    def _columns(self, table: str) -> set[str]:
        return {r[1] for r in self.conn.execute(f"PRAGMA table_info({table})")}

    def meta(self, key: str, default: Any = None) -> Any:
        return self.store.get_meta(key, default)

    @property
    def plan(self) -> dict[str, Any]:
        return dict(self.meta("plan", {}) or {})

    def arms(self) -> list[ArmRow]:
        """Every recorded arm, in plan order."""
        if not self._has("arms"):
            return []
        cols = self._columns("arms")
        order = "ORDER BY position IS NULL, position, rowid" if "position" in cols else "ORDER BY rowid"
        q = f"SELECT name, config, {'meta' if 'meta' in cols else 'NULL'}, " \
            f"{'config_hash' if 'config_hash' in cols else 'NULL'} FROM arms {order}"
        return [ArmRow(n, json.loads(c), json.loads(m or "{}"), h) for n, c, m, h in self.conn.execute(q)]

    def episodes(self, arm: str | None = None) -> list[EpisodeRow]:
        """Episode rows (of `arm`, or all), ordered by arm, task, episode."""
        if not self._has("episodes"):
            return []
        cur = self.conn.execute("SELECT * FROM episodes" + (" WHERE arm=?" if arm else "") + " ORDER BY arm, task, episode",
                                (arm,) if arm else ())
        cols = [c[0] for c in cur.description]
        out = []
        for r in cur:
            d = dict(zip(cols, r, strict=True))
            out.append(EpisodeRow(
                arm=d["arm"], task=d["task"], episode=int(d["episode"]), seed=int(d["seed"]), success=bool(d["success"]),
                steps=int(d["steps"] or 0), status=str(d["status"]), wall_s=float(d["wall_s"] or 0.0),
                decisions=int(d.get("decisions") or 0), calls=json.loads(d.get("calls") or "{}"), error=d.get("error"),
                instruction=d.get("instruction") or "", video=d.get("video"), info=json.loads(d.get("info") or "{}")))
        return out

    def _step_query(self, cols: str, arm: str | None, decisions_only: bool, extra: str = "") -> tuple[str, list[Any]]:
        conds, args = [], []
        if decisions_only:
            conds.append("is_decision=1")
        if arm is not None:
            conds.append("arm=?")
            args.append(arm)
        where = (" WHERE " + " AND ".join(conds)) if conds else ""
        return f"SELECT {cols} FROM decisions{where}{extra}", args

    def steps(self, arm: str | None = None, decisions_only: bool = True) -> list[StepRow]:
        """Step rows with their candidates (decision steps only by default)."""
        if not self._has("decisions"):
            return []
        q, args = self._step_query("arm, task, episode, seed, record", arm, decisions_only,
                                   " ORDER BY arm, task, episode, seed, step")
        return [StepRow.from_record(json.loads(rec), a, t, e, s) for a, t, e, s, rec in self.conn.execute(q, args)]

    def episode_steps(self, key: EpisodeKey) -> list[StepRow]:
        """Every step of one episode, in step order."""
        q = "SELECT record FROM decisions WHERE arm=? AND task=? AND episode=? AND seed=? ORDER BY step"
        return [StepRow.from_record(json.loads(r[0]), key.arm, key.task, key.episode, key.seed)
                for r in self.conn.execute(q, (key.arm, key.task, key.episode, key.seed))]

    def step_stats(self, arm: str) -> list[StepStat]:
        """Latency, calls and timings of every step of `arm` (without parsing candidates)."""
        if not self._has("decisions"):
            return []
        q, args = self._step_query("is_decision, total_s, json_extract(record, '$.calls'), "
                                   "json_extract(record, '$.timings')", arm, False)
        return [StepStat(bool(d), float(t or 0.0), json.loads(c or "{}"), json.loads(tm or "{}"))
                for d, t, c, tm in self.conn.execute(q, args)]

    def mode_counts(self, arm: str) -> dict[str, int]:
        """Verified decisions of `arm` per selection mode."""
        if not self._has("decisions"):
            return {}
        q = "SELECT mode, COUNT(*) FROM decisions WHERE arm=? AND is_decision=1 GROUP BY mode"
        return {str(m): int(n) for m, n in self.conn.execute(q, (arm,))}

    def executed_scores(self) -> list[ExecutedScore]:
        """S_c, Ŝ_a and S of the executed pair of every decision step of an ok episode."""
        ex = "json_extract(d.record, '$.candidates[' || json_extract(d.record, '$.executed') || ']"
        q = f"""
            SELECT d.arm, d.task, d.episode, d.step, e.success, {ex}.s_c'), {ex}.s_a_hat'), {ex}.score')
            FROM decisions d JOIN episodes e
              ON d.arm = e.arm AND d.task = e.task AND d.episode = e.episode AND d.seed = e.seed
            WHERE d.is_decision = 1 AND e.status = 'ok'"""
        return [ExecutedScore(a, t, int(e), int(s), bool(y), c, h, sc) for a, t, e, s, y, c, h, sc in self.conn.execute(q)]

    def candidate_labels(self) -> list[LabelledScore]:
        """One row per scored reasoning trace with a ground-truth label."""
        q = """
            SELECT d.arm, json_extract(r.value, '$.s_c'), json_extract(r.value, '$.label')
            FROM decisions d, json_each(d.record, '$.reasonings') r
            WHERE d.is_decision = 1 AND json_extract(r.value, '$.label') IS NOT NULL
              AND json_extract(r.value, '$.s_c') IS NOT NULL"""
        return [LabelledScore(a, float(s_c), bool(y)) for a, s_c, y in self.conn.execute(q)]

    def first_step(self, arm: str, mode: str, min_batches: int = 1) -> tuple[StepRow, str | None] | None:
        """The first decision of `arm` taken in `mode` with at least `min_batches` batches,
        preferring episodes with a video; with that episode's video path."""
        video = "e.video" if "video" in self._columns("episodes") else "NULL"  # schema 1 has no videos
        q = (f"SELECT d.task, d.episode, d.seed, d.record, {video} FROM decisions d JOIN episodes e "
             "ON d.arm = e.arm AND d.task = e.task AND d.episode = e.episode AND d.seed = e.seed "
             "WHERE d.arm = ? AND d.is_decision = 1 AND d.mode = ? AND d.batches >= ? "
             f"ORDER BY {video} IS NULL, d.episode, d.task, d.seed, d.step LIMIT 1")
        row = self.conn.execute(q, (arm, mode, min_batches)).fetchone()
        if row is None:
            return None
        task, episode, seed, rec, video = row
        return StepRow.from_record(json.loads(rec), arm, task, episode, seed), video

    def failure_counts(self) -> dict[str, dict[str, int]]:
        """arm -> component -> verifier failures over every step: reasoning traces whose S_c
        failed, candidates whose S_a failed, feedback that was unusable (same as summing
        `StepRow.failures`, in SQL); every recorded arm is present, with zeros."""
        out: dict[str, dict[str, int]] = {a.name: dict.fromkeys(COMPONENTS_CHECKED, 0) for a in self.arms()}
        if not self._has("decisions"):
            return out
        queries = {
            "reasoning_verifier": "SELECT d.arm, COUNT(DISTINCT d.rowid || '/' || json_extract(c.value, '$.reasoning_id')) "
                                  "FROM decisions d, json_each(d.record, '$.candidates') c "
                                  "WHERE json_extract(c.value, '$.s_c_ok') = 0 GROUP BY d.arm",
            "action_verifier": "SELECT d.arm, COUNT(*) FROM decisions d, json_each(d.record, '$.candidates') c "
                               "WHERE json_extract(c.value, '$.s_a_ok') = 0 GROUP BY d.arm",
            "feedback": "SELECT d.arm, COUNT(*) FROM decisions d, json_each(d.record, '$.feedback') f "
                        "WHERE json_type(f.value, '$.text') = 'null' GROUP BY d.arm",
        }
        for component, q in queries.items():
            for arm, n in self.conn.execute(q):
                out.setdefault(arm, dict.fromkeys(COMPONENTS_CHECKED, 0))[component] = int(n)
        return out


def read_run(path: str | Path | ResultsStore) -> Run:
    """The record of the run in directory `path` (or its `results.sqlite`, or an open store).

    Opened read-only: reading never changes a store. Use as a context manager to close it.

    Raises:
        FileNotFoundError: no results store there.
        StoreError: not a readable store, or one of a schema version this code cannot read.
    """
    if isinstance(path, ResultsStore):
        return Run(path)
    p = Path(path)
    db = p if p.is_file() else p / "results.sqlite"
    if not db.is_file():
        raise FileNotFoundError(f"{db} not found: is {p} a run directory?")
    return Run(ResultsStore(db, readonly=True))
