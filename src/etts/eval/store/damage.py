"""Damaged results stores: what is wrong with the file, in words, and how to go on."""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3
from pathlib import Path


class StoreError(RuntimeError):
    """The results store cannot be read (not a database, truncated, damaged pages)."""


HEADER = b"SQLite format 3\x00"


def read_only_place(db: Path) -> bool:
    """Whether the store `db` lies in a directory this process cannot write and has no write-ahead
    log to read: SQLite cannot open such a WAL database read-only (it may not create its `-shm`
    index), but the file alone is then the whole store, so it can be opened `immutable`."""
    wal = db.with_name(db.name + "-wal")
    return not os.access(db.parent, os.W_OK) and not (wal.exists() and wal.stat().st_size > 0)


def _header_problem(path: Path) -> str | None:
    """What the file's 100-byte header says is wrong (not SQLite, or shorter than its pages), else None."""
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(100)
    except OSError as e:
        return f"cannot read it: {e}"
    if not head.startswith(HEADER):
        return "it does not start with the SQLite header: overwritten, or not a results store"
    if len(head) < 100:
        return f"truncated: only {size} bytes"
    page = int.from_bytes(head[16:18], "big")
    page = 65536 if page == 1 else page
    pages = int.from_bytes(head[28:32], "big")
    if pages and size < page * pages:
        return f"truncated: {size} bytes, but its header counts {pages} pages of {page} bytes ({page * pages} bytes)"
    return None


#: The JSON columns readers parse: (table, column, NULL allowed). Every value is a JSON object
#: except in `meta`. `decisions.record` is read by SQLite's JSON functions as well, so it must be
#: strict JSON (no NaN); the others are read by Python's `json`.
JSON_COLUMNS = (
    ("decisions", "record", False), ("episodes", "calls", True), ("episodes", "info", True),
    ("arms", "config", False), ("arms", "meta", True), ("meta", "value", False),
)


#: The numeric columns readers convert: (table, column, SQLite storage classes allowed).
NUMBER_COLUMNS = (
    ("episodes", "episode", ("integer",)), ("episodes", "seed", ("integer",)),
    ("episodes", "success", ("integer", "null")), ("episodes", "steps", ("integer", "null")),
    ("episodes", "wall_s", ("real", "integer", "null")), ("episodes", "decisions", ("integer", "null")),
    ("decisions", "episode", ("integer",)), ("decisions", "seed", ("integer",)), ("decisions", "step", ("integer",)),
    ("decisions", "is_decision", ("integer",)), ("decisions", "batches", ("integer", "null")),
    ("decisions", "total_s", ("real", "integer", "null")),
)
#: The JSON type (a Python class) of the meta values readers use beyond the schema version.
META_TYPES: dict[str, type] = {"plan": dict, "environments": list}


def _strict(constant: str) -> None:
    raise ValueError(f"{constant} is not JSON")


def json_ok(table: str, column: str, value: object) -> bool:
    """Whether `value` of `table.column` reads as the JSON its readers expect (see `JSON_COLUMNS`)."""
    spec = next((c for c in JSON_COLUMNS if c[:2] == (table, column)), None)
    if spec is None:
        return True
    if value is None:
        return spec[2]
    if not isinstance(value, str | bytes):
        return False
    try:
        data = json.loads(value, parse_constant=_strict) if table == "decisions" else json.loads(value)
    except ValueError:  # JSONDecodeError, bad UTF-8, NaN where strict JSON is needed
        return False
    return isinstance(data, dict) if table != "meta" else True


def _columns(con: sqlite3.Connection, table: str) -> set[str]:
    return {r[1] for r in con.execute(f"PRAGMA table_info({table})")}


def _bad_rows(con: sqlite3.Connection, table: str, column: str) -> list[object]:
    """Keys (rowids; `meta`'s keys) of up to six rows of `table` whose `column` does not read as JSON."""
    key = "key" if table == "meta" else "rowid"
    if table == "decisions":  # the big table: checked in SQL (CASE, because json_type raises on malformed text)
        q = (f"SELECT rowid FROM decisions WHERE {column} IS NULL OR CASE WHEN json_valid({column}) "
             f"THEN json_type({column}) <> 'object' ELSE 1 END ORDER BY rowid LIMIT 6")
        return [r[0] for r in con.execute(q)]
    bad = []
    for k, value in con.execute(f"SELECT {key}, {column} FROM {table} ORDER BY {key}"):
        if not json_ok(table, column, value):
            bad.append(k)
            if len(bad) == 6:
                break
    return bad


def _describe_bad(table: str, column: str, rows: list[object]) -> str:
    shown = ", ".join(map(repr if table == "meta" else str, rows[:5])) + (", ..." if len(rows) > 5 else "")
    what = "JSON" if table == "meta" else "a JSON object"
    return f"{table}.{column} is not {what} in {'key' if table == 'meta' else 'row'}{'s' * (len(rows) > 1)} {shown}"


def integrity_problems(con: sqlite3.Connection) -> list[str]:
    """What SQLite's full integrity check and a parse of every JSON column find wrong (empty: none).

    The header check and a walk of the tables miss damaged pages in the middle of the file and
    rows whose JSON was overwritten; a writer must not touch such a store, so `etts run` checks
    this before it writes anything.

    Raises:
        sqlite3.DatabaseError: the file is too damaged for the check itself to run.
    """
    rows = [r[0] for r in con.execute("PRAGMA integrity_check(5)")]
    if rows != ["ok"]:
        lines = [line.strip() for r in rows for line in r.splitlines()]
        return ["integrity_check: " + "; ".join(x for x in lines if x and x != "*** in database main ***")]
    problems = []
    for table, column, _ in JSON_COLUMNS:
        if column in _columns(con, table) and (bad := _bad_rows(con, table, column)):
            problems.append(_describe_bad(table, column, bad))
    for table, column, kinds in NUMBER_COLUMNS:
        if column in _columns(con, table):
            allowed = ", ".join(f"'{k}'" for k in kinds)
            rows = [r[0] for r in con.execute(f"SELECT rowid FROM {table} WHERE typeof({column}) NOT IN ({allowed}) "
                                              "ORDER BY rowid LIMIT 6")]
            if rows:
                what = "an integer" if "real" not in kinds else "a number"
                problems.append(f"{table}.{column} is not {what} in {_rows_text('row', rows)}")
    if "meta" in {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}:
        for key, kind in META_TYPES.items():
            row = con.execute("SELECT value FROM meta WHERE key=?", (key,)).fetchone()
            if row and json_ok("meta", "value", row[0]) and not isinstance(json.loads(row[0]), kind):
                problems.append(f"meta.value of key {key!r} is not a JSON {'object' if kind is dict else 'array'}")
    return problems


def _rows_text(word: str, rows: list[object]) -> str:
    shown = ", ".join(map(str, rows[:5])) + (", ..." if len(rows) > 5 else "")
    return f"{word}{'s' * (len(rows) > 1)} {shown}"


def _way_on(path: Path, header: str | None) -> str:
    salvage = ("" if header and "SQLite header" in header else
               f"The readable episodes can be copied to a new run directory with `etts recover {path.parent} NEW_DIR` "
               "(then resume into NEW_DIR). ")
    return f"{salvage}To go on without it, run again with another --out (or move this directory away)"


def integrity_message(path: Path, problems: list[str]) -> str:
    """The damaged-store message for what `integrity_problems` found in the store at `path`."""
    return f"{path} is damaged ({'; '.join(problems)}). {_way_on(path, None)}"


def damage_message(path: Path, error: BaseException) -> str:
    """What is wrong with the store at `path` (its header, SQLite's integrity check) and how to go on."""
    header = _header_problem(path)
    detail = f"{header}; SQLite: {error}" if header else f"SQLite: {error}"
    try:
        con = sqlite3.connect(path, timeout=5.0)
        try:
            con.execute("PRAGMA query_only=1")
            rows = [r[0] for r in con.execute("PRAGMA integrity_check(5)")]
            if rows and rows != ["ok"]:
                detail += "; integrity_check: " + "; ".join(rows)
        finally:
            con.close()
    except sqlite3.DatabaseError as e:
        if str(e) != str(error):
            detail += f"; integrity_check: {e}"
    return f"{path} is damaged ({detail}). {_way_on(path, header)}"


def is_damage(e: sqlite3.DatabaseError) -> bool:
    """True for errors of the file itself, not of a busy or locked database nor of the disk or
    file system under it (`storage_problem`)."""
    text = str(e).lower()
    if _sqlite_storage(e) is not None:
        return False
    return not (isinstance(e, sqlite3.OperationalError) and ("locked" in text or "busy" in text))


#: SQLite's result codes for a disk or file system that refuses, not a damaged file.
_FULL, _NO_WRITE, _IO = ("SQLITE_FULL",), ("SQLITE_READONLY", "SQLITE_CANTOPEN", "SQLITE_PERM"), ("SQLITE_IOERR",)


def _sqlite_storage(e: BaseException) -> str | None:
    """"full", "no write" or "io" for a SQLite error of the storage under the database, else None."""
    if not isinstance(e, sqlite3.Error):
        return None
    name, text = str(getattr(e, "sqlite_errorname", "") or ""), str(e).lower()
    if name.startswith(_FULL) or "disk is full" in text:
        return "full"
    if name.startswith(_NO_WRITE) or "readonly database" in text or "unable to open database file" in text:
        return "no write"
    if name.startswith(_IO) or "disk i/o error" in text:
        return "io"
    return None


def _free(path: Path) -> str:
    """`, N MB free` on the file system of `path` (its nearest existing ancestor), or empty."""
    import shutil

    for p in (path, *path.parents):
        if p.exists():
            with contextlib.suppress(OSError):
                return f", {shutil.disk_usage(p).free / 1e6:.1f} MB free"
            break
    return ""


def _writable_note(path: Path) -> str:
    parent = path if path.is_dir() else path.parent
    if parent.exists() and not os.access(parent, os.W_OK):
        return f"{parent} is not writable (its permissions, or a read-only file system)"
    return f"check that {parent} is readable and writable"


def storage_problem(e: BaseException, path: Path, resume: bool = False) -> str | None:
    """A one-line message for an error of the disk or file system under `path` (a full disk, a
    read-only or unwritable directory, a path that is a file where a directory belongs or the
    other way round), naming the path and the fix; None for any other error.

    Args:
        e: an `OSError` or a `sqlite3.Error`.
        path: the file the command was reading or writing (an `OSError`'s own file name wins).
        resume: the command was a run, which goes on with `--resume`.
    """
    import errno

    kind = _sqlite_storage(e)
    where = Path(e.filename) if isinstance(e, OSError) and e.filename else path
    if isinstance(e, OSError):
        code = e.errno
        kind = ("full" if code in (errno.ENOSPC, errno.EDQUOT) else
                "no write" if code in (errno.EROFS, errno.EACCES, errno.EPERM) else
                "kind" if code in (errno.EISDIR, errno.ENOTDIR, errno.EEXIST) else
                "os" if e.filename and not isinstance(e, ConnectionError) else None)  # a socket's error is no file's
    if kind is None:
        return None
    cause = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
    if kind == "full":
        again = ("run it again with --resume: every episode written before is in the store" if resume
                 else "run the command again")
        return f"the disk holding {where} is full ({cause}{_free(where)}): nothing half-written was kept; free space and {again}"
    if kind == "no write":
        return f"cannot write {where} ({cause}): {_writable_note(where)}"
    if kind == "kind":
        if isinstance(e, IsADirectoryError):
            return f"{where} is a directory where a file belongs: move it away, or choose another --out"
        blocker = next((p for p in (where, *where.parents) if p.exists() and not p.is_dir()), where)
        return f"{blocker} is a file where a directory belongs: move it away, or choose another --out"
    return f"{where}: {cause}"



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
    from etts.eval.store import SCHEMA_VERSION, VERSION_KEY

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
    from etts.eval.store import VERSION_KEY, ResultsStore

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
        return f"cannot write {dst.parent}: {_writable_note(base / 'x')}; choose another NEW_DIR"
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
        why = (storage_problem(e, dst) or str(e) if isinstance(e, OSError | StoreError) or _sqlite_storage(e)
               else f"nothing in {src} is readable ({e})")
        print(f"etts: error: {why}", file=sys.stderr)
        return 2
    more = "" if n["complete"] else " (and any on the pages that could not be read)"
    print(f"{dst}: {n['episodes_kept']} episodes recovered, {n['episodes_dropped']} unreadable, malformed or incomplete "
          f"dropped{more}; continue with `etts run ... --out {args.new_dir} --resume`")
    return 0
