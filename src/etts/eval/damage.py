"""Damaged results stores: what is wrong with the file, in words, and how to go on."""

from __future__ import annotations

import sqlite3
from pathlib import Path


class StoreError(RuntimeError):
    """The results store cannot be read (not a database, truncated, damaged pages)."""


HEADER = b"SQLite format 3\x00"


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
    salvage = ("" if header and "SQLite header" in header else
               f"The readable episodes can be copied to a new run directory with `etts recover {path.parent} NEW_DIR` "
               "(then resume into NEW_DIR). ")
    return (f"{path} is damaged ({detail}). {salvage}To go on without it, run again with another --out "
            "(or move this directory away)")


def is_damage(e: sqlite3.DatabaseError) -> bool:
    """True for errors of the file itself, not of a busy or locked database."""
    text = str(e).lower()
    return not (isinstance(e, sqlite3.OperationalError) and ("locked" in text or "busy" in text))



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


def salvage(src: Path, dst: Path) -> dict[str, int]:
    """Copies the readable rows of a damaged store into a new store at `dst`; returns episodes kept
    and dropped. An episode is kept only with every one of its step rows, so `--resume` into the
    new store runs the others again."""
    from etts.eval.store import ResultsStore

    con = sqlite3.connect(f"file:{src}?mode=ro", uri=True)
    try:
        con.execute("PRAGMA writable_schema=ON")  # read a schema whose tables point past a truncated end
        tables = {t: _rows(con, t) for t in ("arms", "meta", "episodes", "decisions")}
    finally:
        con.close()
    if not any(cols for cols, _, _ in tables.values()):
        raise sqlite3.DatabaseError("no table of a results store could be read")
    steps: dict[tuple, int] = {}
    for row in tables["decisions"][1]:
        steps[row[:4]] = steps.get(row[:4], 0) + 1
    ep_cols, ep_rows, _ = tables["episodes"]
    keep = [r for r in ep_rows if steps.get(r[:4], 0) == (r[ep_cols.index("steps")] or 0)] if ep_cols else []
    kept = {r[:4] for r in keep}
    with ResultsStore(dst) as out, out.conn:
        for table, (cols, rows, _) in tables.items():
            if table == "episodes":
                rows = keep
            elif table == "decisions":
                rows = [r for r in rows if r[:4] in kept]
            if cols and rows:
                out.conn.executemany(f"INSERT OR REPLACE INTO {table} ({', '.join(cols)}) VALUES "
                                     f"({', '.join('?' * len(cols))})", rows)
    return {"episodes_kept": len(keep), "episodes_dropped": len(ep_rows) - len(keep)}


def recover_main(argv: list[str]) -> int:
    """`etts recover DIR NEW_DIR`: copy the readable episodes of a damaged store into a new run directory."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="etts recover", description="Copy a damaged store's readable episodes to a new run directory.")
    p.add_argument("dir", help="run directory whose results.sqlite is damaged")
    p.add_argument("new_dir", help="new run directory (must not hold a store)")
    args = p.parse_args(argv)
    src, dst = Path(args.dir) / "results.sqlite", Path(args.new_dir) / "results.sqlite"
    if not src.is_file() or dst.exists():
        why = f"{src} not found" if not src.is_file() else f"{dst} exists; choose a new directory"
        print(f"etts: error: {why}", file=sys.stderr)
        return 2
    try:
        n = salvage(src, dst)
    except sqlite3.DatabaseError as e:
        dst.unlink(missing_ok=True)
        print(f"etts: error: nothing in {src} is readable ({e})", file=sys.stderr)
        return 2
    print(f"{dst}: {n['episodes_kept']} episodes recovered, {n['episodes_dropped']} unreadable or incomplete dropped; "
          f"continue with `etts run ... --out {args.new_dir} --resume`")
    return 0
