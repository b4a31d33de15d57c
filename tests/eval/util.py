"""Helpers shared by the eval tests."""

from __future__ import annotations

import sqlite3


def episode_count(db) -> int:
    """Episodes in a store being written by another process (0 while it has no table yet)."""
    try:
        con = sqlite3.connect(db, timeout=5)
        try:
            return int(con.execute("SELECT COUNT(*) FROM episodes").fetchone()[0])
        finally:
            con.close()
    except sqlite3.OperationalError:
        return 0
