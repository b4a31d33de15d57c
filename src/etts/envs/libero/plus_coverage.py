"""Which LIBERO-Plus tasks an asset tree covers: per category, the runnable tasks and the missing files.

`coverage()` checks tasks with `plus_sim.missing_files`. The files a task needs are decided by its
problem class (the scene) and its object and fixture categories, so tasks whose BDDL files agree on
those share one check. The result is cached next to the private LIBERO-Plus config, keyed by the
asset tree; `etts list envs` prints `lines()`.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sys
from collections import Counter
from typing import Any

from etts.envs.libero import plus_sim as sim
from etts.envs.libero import plus_tasks as pt

_PROBLEM = re.compile(r"\(problem\s+(\S+?)\)")
_BLOCK = re.compile(r"\(:(?:objects|fixtures)\s*(.*?)\)", re.S)


def _needs_key(t: pt.PlusTask) -> tuple[str, ...]:
    """(problem class, sorted categories) from the task's BDDL file: what decides its asset files."""
    text = (pt.package_root() / "bddl_files" / t.suite / t.bddl_file).read_text()
    m = _PROBLEM.search(text)
    cats = {c for block in _BLOCK.findall(text) for c in re.findall(r"-\s*(\S+)", block)}
    return (m.group(1).lower() if m else t.bddl_file, *sorted(cats))


def _cache_path(root: str) -> str:
    key = hashlib.sha1(f"v2|{root}|{os.stat(root).st_mtime_ns}".encode()).hexdigest()[:12]
    return str(sim.config_dir() / f"coverage-{key}.json")


def coverage(assets: str = "") -> dict[str, Any]:
    """{assets, cache, categories: {category: {tasks, runnable, missing: {file: tasks needing it}}}, tasks: {name: files}}."""
    sim.load()
    sim.use_assets(assets or sim.default_assets())
    root = sim.asset_root()
    path = _cache_path(root)
    if os.path.isfile(path):
        with open(path) as f:
            return json.load(f)
    print(f"checking the LIBERO-Plus asset tree {root} (once; cached in {path})", file=sys.stderr)
    by_key: dict[tuple[str, ...], list[str]] = {}
    cats: dict[str, dict[str, Any]] = {c: {"tasks": 0, "runnable": 0, "missing": Counter()} for c in pt.CATEGORIES}
    per_task: dict[str, list[str]] = {}
    for suite in pt.SUITES:
        for t in pt.suite_tasks(suite):
            key = _needs_key(t)
            if key not in by_key:
                by_key[key] = sim.missing_files(t)
            files = by_key[key]
            c = cats[t.category]
            c["tasks"] += 1
            c["runnable"] += not files
            c["missing"].update(files)
            if files:
                per_task[t.task_name] = files
    out = {"assets": root, "cache": path,
           "categories": {k: {**v, "missing": dict(v["missing"].most_common())} for k, v in cats.items()},
           "tasks": per_task}
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as f:
        json.dump(out, f)
    os.replace(tmp, path)
    return out


def lines(assets: str = "") -> list[str]:
    """The `etts list envs` rows: per category, tasks, runnable tasks and the missing files."""
    cov = coverage(assets)
    cats = cov["categories"]
    total = sum(c["tasks"] for c in cats.values())
    runnable = sum(c["runnable"] for c in cats.values())
    out = [f"    assets {cov['assets']}: {runnable} of {total} tasks runnable "
           f"(every missing file of every task: {cov['cache']})"]
    for name, c in cats.items():
        miss = c["missing"]
        text = "" if not miss else f"; {len(miss)} files missing, e.g. {', '.join(list(miss)[:2])}"
        out.append(f"    {name:<11} {c['runnable']:>5} / {c['tasks']:<5} runnable{text}")
    return out
