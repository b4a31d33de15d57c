"""`etts recover DIR NEW_DIR`: the readable, well-formed episodes of a damaged store, copied to a new store."""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3
from pathlib import Path

from etts.eval.store.damage import (
    META_TYPES,
    NUMBER_COLUMNS,
    StoreError,
    json_ok,
    read_only_place,
    sqlite_storage,
    storage_problem,
    writable_note,
)
from etts.eval.store.results import SCHEMA_VERSION, VERSION_KEY, ResultsStore


def _rows(con: sqlite3.Connection, table: str) -> tuple[list[str], list[tuple], bool]:
    """(columns, readable rows, complete?) of `table`, read from both ends past a damaged page."""
    try:
        cols = [r[1] for r in con.execute(f"PRAGMA table_info({table})")]
    except sqlite3.DatabaseError:
        return [], [], False
    got: dict[int, tuple] = {}
    complete = True
    for order in ("ASC", "DESC"):
        try:
            for row in con.execute(f"SELECT rowid, * FROM {table} ORDER BY rowid {order}"):
                got[row[0]] = row[1:]
            break  # read to the end without an error: nothing more to find the other way
        except sqlite3.DatabaseError:
            complete = False
    return cols, [got[k] for k in sorted(got)], complete


_STORAGE_CLASS = {type(None): "null", int: "integer", float: "real", str: "text", bytes: "blob"}


def _well_formed(table: str, cols: list[str], row: tuple) -> bool:
    """Whether a row read by `_rows` passes what `integrity_problems` checks of its JSON and numbers."""
    values = dict(zip(cols, row, strict=True))
    kinds = {c: k for t, c, k in NUMBER_COLUMNS if t == table}
    if any(_STORAGE_CLASS.get(type(values[c])) not in k for c, k in kinds.items() if c in values):
        return False
    if not all(json_ok(table, col, value) for col, value in values.items()):
        return False
    kind = META_TYPES.get(values.get("key")) if table == "meta" else None  # type: ignore[arg-type]
    return kind is None or isinstance(json.loads(values["value"]), kind)


def _read_tables(src: Path) -> dict[str, tuple[list[str], list[tuple], bool]]:
    """table -> (columns, readable rows, complete?) of the four tables of the store at `src`."""
    con = sqlite3.connect(src.resolve().as_uri() + ("?immutable=1" if read_only_place(src) else "?mode=ro"), uri=True)
    try:
        con.execute("PRAGMA writable_schema=ON")  # read a schema whose tables point past a truncated end
        return {t: _rows(con, t) for t in ("arms", "meta", "episodes", "decisions")}
    finally:
        con.close()


def _refuse_newer(src: Path, meta: tuple[list[str], list[tuple], bool]) -> None:
    """Raises `StoreError` for a store of a newer schema than this etts writes (its rows would lose fields)."""
    cols, rows, _ = meta
    for row in rows if "key" in cols and "value" in cols else []:
        if row[cols.index("key")] == VERSION_KEY and json_ok("meta", "value", raw := row[cols.index("value")]):
            version = json.loads(raw)
            if isinstance(version, int) and version > SCHEMA_VERSION:
                raise StoreError(f"{src} has results-store schema version {version}, newer than this etts reads "
                                 f"(versions 1 to {SCHEMA_VERSION}): recover it with a newer etts")


def salvage(src: Path, dst: Path) -> dict[str, int]:
    """Copies the readable, well-formed rows of a damaged store into a new store at `dst`.

    An episode is kept only with every one of its step rows, and only when each of them (and the
    episode's own row) holds the JSON its readers expect, so `--resume` into the new store runs the
    others again and the new store passes `integrity_problems`. Arm and meta rows whose JSON does
    not parse are left out; the new store carries this etts's schema version.

    Returns:
        `episodes_kept`; `episodes_dropped`, the episodes seen (as a row or in step rows) but not
        kept; `complete`, 1 when the episodes and step tables were read to the end, else 0 (more
        episodes may have been lost on pages that could not be read).

    Raises:
        sqlite3.DatabaseError: no table could be read, or no episode could while some were lost.
    """
    tables = _read_tables(src)
    if not any(cols for cols, _, _ in tables.values()):
        raise sqlite3.DatabaseError("no table of a results store could be read")
    step_cols, step_rows, steps_complete = tables["decisions"]
    ep_cols, ep_rows, eps_complete = tables["episodes"]
    steps: dict[tuple, int] = {}
    broken: set[tuple] = set()
    for row in step_rows:
        steps[row[:4]] = steps.get(row[:4], 0) + 1
        if not _well_formed("decisions", step_cols, row):
            broken.add(row[:4])
    keep = [r for r in ep_rows if r[:4] not in broken and _well_formed("episodes", ep_cols, r)
            and steps.get(r[:4], 0) == (r[ep_cols.index("steps")] or 0)] if ep_cols else []
    kept = {r[:4] for r in keep}
    seen = {r[:4] for r in ep_rows} | set(steps)
    complete = eps_complete and steps_complete
    if not keep and not complete:
        raise sqlite3.DatabaseError("no episode could be read: the pages of its tables are damaged or missing")
    _refuse_newer(src, tables["meta"])
    rows_of = {"episodes": keep, "decisions": [r for r in step_rows if r[:4] in kept]}
    with ResultsStore(dst) as out, out.conn:
        for table, (cols, rows, _) in tables.items():
            rows = rows_of[table] if table in rows_of else [r for r in rows if _well_formed(table, cols, r)]
            if table == "meta":  # the new store's own version stands: its layout is this etts's
                rows = [r for r in rows if r[cols.index("key")] != VERSION_KEY]
            if cols and rows:
                out.conn.executemany(f"INSERT OR REPLACE INTO {table} ({', '.join(cols)}) VALUES "
                                     f"({', '.join('?' * len(cols))})", rows)
    return {"episodes_kept": len(keep), "episodes_dropped": len(seen - kept), "complete": int(complete)}


def _recover_refusal(src: Path, dst: Path) -> str | None:
    """Why `etts recover` cannot start (no store to read, a new directory that holds one or cannot be written)."""
    if not src.is_file():
        return f"{src} not found"
    if dst.exists():
        return f"{dst} exists; choose a new directory"
    base = next(p for p in (dst.parent, *dst.parents) if p.exists())
    if not base.is_dir():
        return f"{base} is a file where a directory belongs: choose another NEW_DIR"
    if not os.access(base, os.W_OK):
        return f"cannot write {dst.parent}: {writable_note(base / 'x')}; choose another NEW_DIR"
    return None


def recover_main(argv: list[str]) -> int:
    """`etts recover DIR NEW_DIR`: copy the readable episodes of a damaged store into a new run directory."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="etts recover", description="Copy a damaged store's readable episodes to a new run directory.")
    p.add_argument("dir", help="run directory whose results.sqlite is damaged")
    p.add_argument("new_dir", help="new run directory (must not hold a store)")
    args = p.parse_args(argv)
    src, dst = Path(args.dir) / "results.sqlite", Path(args.new_dir) / "results.sqlite"
    if why := _recover_refusal(src, dst):
        print(f"etts: error: {why}", file=sys.stderr)
        return 2
    try:
        n = salvage(src, dst)
    except (OSError, sqlite3.Error, StoreError) as e:
        for suffix in ("", "-wal", "-shm"):
            with contextlib.suppress(OSError):
                dst.with_name(dst.name + suffix).unlink(missing_ok=True)
        why = (storage_problem(e, dst) or str(e) if isinstance(e, OSError | StoreError) or sqlite_storage(e)
               else f"nothing in {src} is readable ({e})")
        print(f"etts: error: {why}", file=sys.stderr)
        return 2
    more = "" if n["complete"] else " (and any on the pages that could not be read)"
    print(f"{dst}: {n['episodes_kept']} episodes recovered, {n['episodes_dropped']} unreadable, malformed or incomplete "
          f"dropped{more}; continue with `etts run ... --out {args.new_dir} --resume`")
    return 0
