"""The body of `etts run`: lock the store, check it, run, summarise, and say how it went.

Order matters: the store's lock is taken and every check (a readable store, no episodes without
`--resume`, each resumed arm recorded with the same config) passes before anything in the run
directory is written, so a refused run leaves the directory as it found it. Exit codes are
`EXIT_OK`, `EXIT_REFUSED` (nothing ran), `EXIT_EPISODE_ERRORS` (ran, some episodes errored) and
`EXIT_STOPPED`, the same code, for a run its infrastructure stopped (a Ray cluster that went down:
what finished is in the store, and `--resume` runs the rest).
"""

from __future__ import annotations

import argparse
import contextlib
import sqlite3
import sys
from collections import Counter
from pathlib import Path

from etts.cli import EXIT_INTERRUPTED
from etts.config import to_dict
from etts.eval.ray_runner import InfrastructureError
from etts.eval.store.binding import StoreMismatch, check_resume
from etts.eval.store.damage import StoreError, damage_message, is_damage, storage_problem
from etts.eval.store.files import write_atomic
from etts.eval.store.lock import StoreLock, StoreLocked
from etts.eval.store.results import ResultsStore
from etts.spec.plan import RunPlan

#: `etts run` exit codes (docs/evaluation.md): 0 every episode ran; 2 nothing ran (bad config or
#: flags, a store that is damaged, locked or holds another config); 3 the run ended with errored episodes,
#: or was stopped by its infrastructure (resume it).
EXIT_OK, EXIT_REFUSED, EXIT_EPISODE_ERRORS = 0, 2, 3
EXIT_STOPPED = EXIT_EPISODE_ERRORS


def damaged(e: BaseException, db: Path, resume: bool = False) -> str | None:
    """The message for `e` when it is a damaged store (a `StoreError` or SQLite's own error) or a
    disk or file system that refused (full, read-only: `storage_problem`; `resume` for a run), else None."""
    if isinstance(e, OSError | sqlite3.Error) and (msg := storage_problem(e, db, resume)):
        return msg
    if isinstance(e, StoreError):
        return str(e)
    if isinstance(e, sqlite3.DatabaseError) and is_damage(e):
        return damage_message(db, e)
    return None


def _fail(msg: object) -> int:
    print(f"etts: error: {msg}", file=sys.stderr)
    return EXIT_REFUSED


def _remove_new(out: Path, db: Path, new_dir: bool) -> None:
    """Removes what a refused run created in a directory that held no store."""
    for suffix in ("", "-wal", "-shm"):
        db.with_name(db.name + suffix).unlink(missing_ok=True)
    for name in ("config.yaml", ".config.yaml.part"):
        (out / name).unlink(missing_ok=True)
    if new_dir:
        with contextlib.suppress(OSError):  # not empty: something else was put there meanwhile
            out.rmdir()


def execute(plan: RunPlan, args: argparse.Namespace) -> int:
    """Runs `plan` as `etts run` was asked to (`args` from its parser); returns the exit code."""
    out = plan.base.out_dir()
    db = out / "results.sqlite"
    new_dir, new_db = not out.exists(), not db.exists()
    lock = StoreLock(db)
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock.acquire()
    except (StoreLocked, OSError) as e:
        if new_dir and out.is_dir():
            _remove_new(out, db, new_dir)
        return _fail(damaged(e, out if isinstance(e, OSError) and not out.is_dir() else db) or e)
    ran = False
    try:
        if note := lock.stale_note():
            print(f"etts: warning: {note}", file=sys.stderr)
        if not new_db:  # checked read-only first: a refusal writes nothing
            with ResultsStore(db, readonly=True) as ro:
                check_resume(ro.recorded_configs(), ro.episode_counts(),
                             {a: to_dict(c) for a, c in plan.arms.items()}, args.resume, args.reset_arm, str(db))
        code = _run(plan, args, db)
        ran = True
        return code
    except InfrastructureError as e:
        print(f"etts: error: {e}", file=sys.stderr)
        return EXIT_STOPPED
    except KeyboardInterrupt:
        print(f"\netts: interrupted; every episode that finished is in {db}: rerun with --resume to run the rest",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except (StoreMismatch, RuntimeError, KeyError, ValueError) as e:
        return _fail(damaged(e, db) or (e.args[0] if isinstance(e, KeyError) and e.args else e))
    except (sqlite3.DatabaseError, OSError) as e:
        if (msg := damaged(e, db, resume=True)) is None:
            raise
        return _fail(msg)
    finally:
        lock.release()
        if new_db and not ran and _empty(db):
            _remove_new(out, db, new_dir)


def _empty(db: Path) -> bool:
    if not db.exists():
        return True
    try:
        with ResultsStore(db, readonly=True) as store:
            return not store.episode_counts()
    except (StoreError, sqlite3.DatabaseError):
        return False


def _run(plan: RunPlan, args: argparse.Namespace, db: Path) -> int:
    from etts.eval.report.metrics import dump_summaries, format_table, summarize_store
    from etts.eval.store.reader import read_run

    out = db.parent
    with ResultsStore(db) as store:
        kw = {"resume": args.resume, "progress": not args.no_progress, "retry_errors": args.retry_errors,
              "reset": args.reset_arm}
        if args.runner == "ray":
            from etts.eval.ray_runner import run_ray

            run_ray(plan, store, workers=args.workers, address=args.address, gpus_per_worker=args.gpus_per_worker, **kw)
        else:
            from etts.eval.runner import run_local

            run_local(plan, store, **kw)
        # with --arms, every arm in the store: a store filled a few arms at a time gets its whole table
        run = read_run(store)
        summaries = summarize_store(run, None if args.arms else list(plan.arms), baseline=plan.baseline)
        episodes = [e for e in run.episodes() if e.arm in plan.arms]
    errors = Counter(e.arm for e in episodes if not e.ok)
    table = format_table(summaries)
    write_atomic(out / "summary.md", table + "\n")
    write_atomic(out / "summary.json", dump_summaries(summaries) + "\n")
    print(f"\n{plan.base.name}: {db}\n")
    print(table)
    where = f"the `error` column of {db} (status 'error')"
    if not args.no_report:
        from etts.eval.report.page import write_report

        md, page = write_report(out)
        print(f"\nreport: {md}  {page}")
        where = f"the Errors section of {md} and " + where
    if failed := sum(errors.values()):
        per_arm = ", ".join(f"{a} {n}" for a, n in errors.items())
        print(f"\netts: {failed} of {len(episodes)} episodes errored ({per_arm}); tracebacks in "
              f"{where}; rerun them with --resume --retry-errors (exit code {EXIT_EPISODE_ERRORS})", file=sys.stderr)
        return EXIT_EPISODE_ERRORS
    return EXIT_OK
