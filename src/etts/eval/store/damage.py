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
    if sqlite_storage(e) is not None:
        return False
    return not (isinstance(e, sqlite3.OperationalError) and ("locked" in text or "busy" in text))


#: SQLite's result codes for a disk or file system that refuses, not a damaged file.
_FULL, _NO_WRITE, _IO = ("SQLITE_FULL",), ("SQLITE_READONLY", "SQLITE_CANTOPEN", "SQLITE_PERM"), ("SQLITE_IOERR",)


def sqlite_storage(e: BaseException) -> str | None:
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


def writable_note(path: Path) -> str:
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

    kind = sqlite_storage(e)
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
        return f"cannot write {where} ({cause}): {writable_note(where)}"
    if kind == "kind":
        if isinstance(e, IsADirectoryError):
            return f"{where} is a directory where a file belongs: move it away, or choose another --out"
        blocker = next((p for p in (where, *where.parents) if p.exists() and not p.is_dir()), where)
        return f"{blocker} is a file where a directory belongs: move it away, or choose another --out"
    return f"{where}: {cause}"
