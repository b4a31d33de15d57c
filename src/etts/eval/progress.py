"""The run's progress display: a bar with ETA, and a line with the running success rate per arm.

On a terminal it is a tqdm bar; when stderr is not one (a log file, a pipe, CI) it prints a plain
line (done, rate, remaining time, errors, success per arm) after the first episode and then every
`interval` seconds, instead of cursor codes.
"""

from __future__ import annotations

import shutil
import sys
import time
from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from etts.eval.store.results import EpisodeResult

if TYPE_CHECKING:
    from etts.spec.plan import RunPlan


class Progress:
    """tqdm bar (episodes done, rate, ETA, errors) plus a status line `arm s/n` per arm.

    Args:
        total: episodes to run.
        arms: arm names in display order.
        enabled: when False (or nothing to run) nothing is drawn.
        plain: plain lines instead of a bar (default: when stderr is not a terminal).
        interval: seconds between plain lines.
    """

    def __init__(self, total: int, arms: list[str], enabled: bool = True, plain: bool | None = None,
                 interval: float = 30.0) -> None:
        self.arms = arms
        self.total = total
        self.wins: Counter[str] = Counter()
        self.seen: Counter[str] = Counter()
        self.errors = 0
        self._bar: Any = None
        self._line: Any = None
        self._last = 0.0
        self._start = time.monotonic()
        self.interval = interval
        self.plain = enabled and total > 0 and (not sys.stderr.isatty() if plain is None else plain)
        if enabled and total > 0 and not self.plain:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc="episodes", unit="ep", file=sys.stderr, dynamic_ncols=True,
                             mininterval=0.5)
            self._line = tqdm(total=0, position=1, bar_format="{desc}", file=sys.stderr, leave=True)

    def status(self) -> str:
        """`SR arm s/n ...` for the arms seen so far, in plan order."""
        parts = [f"{a} {self.wins[a]}/{self.seen[a]}" for a in self.arms if self.seen[a]]
        return "SR  " + "  ".join(parts)

    def plain_line(self) -> str:
        """`etts: 12/68 episodes (18%), 0.52 ep/s, about 1m50s left, 0 errors | SR ...`."""
        done = sum(self.seen.values())
        elapsed = max(time.monotonic() - self._start, 1e-9)
        rate = done / elapsed
        left = f", about {_duration((self.total - done) / rate)} left" if done and done < self.total else ""
        return (f"etts: {done}/{self.total} episodes ({100 * done / max(self.total, 1):.0f}%), {rate:.2f} ep/s"
                f"{left}, {self.errors} errors | {self.status()}")

    def update(self, res: EpisodeResult) -> None:
        arm = res.key.arm
        self.seen[arm] += 1
        self.wins[arm] += int(res.success and res.status == "ok")
        self.errors += int(res.status != "ok")
        if self.plain:
            now = time.monotonic()
            if sum(self.seen.values()) == 1 or now - self._last >= self.interval:
                self._last = now
                print(self.plain_line(), file=sys.stderr, flush=True)
            return
        if self._bar is None:
            return
        if self.errors:
            self._bar.set_postfix_str(f"errors={self.errors}", refresh=False)
        self._bar.update(1)
        width = shutil.get_terminal_size((120, 20)).columns - 1
        text = self.status()
        now = time.monotonic()
        if now - self._last >= 0.5:
            self._last = now
            self._line.set_description_str(text if len(text) <= width else text[: width - 1] + "…")

    def close(self) -> None:
        if self.plain and sum(self.seen.values()) > 1:
            print(self.plain_line(), file=sys.stderr, flush=True)
            self.plain = False
        if self._bar is not None:
            self._line.set_description_str(self.status())
            self._bar.close()
            self._line.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _duration(seconds: float) -> str:
    """`45s`, `3m05s`, `2h10m`."""
    s = round(seconds)
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


def size_line(plan: RunPlan, tasks: Callable[[str], list[Any]], total: int, to_run: int) -> str:
    """`etts: NAME: 2 arms × 4 tasks × 10 episodes = 80 episodes; 12 already in the store, 68 to run`.

    `total` is the plan's number of episodes (more than arms × tasks × episodes when every
    episode runs under several seeds).
    """
    shapes = {arm: (len(tasks(arm)), cfg.episodes) for arm, cfg in plan.arms.items()}
    kinds = set(shapes.values())
    if len(kinds) == 1:
        t, e = kinds.pop()
        shape = f"{_n(len(shapes), 'arm')} × {_n(t, 'task')} × {_n(e, 'episode')}"
    else:
        shape = f"{_n(len(shapes), 'arm')} (tasks × episodes: " + ", ".join(f"{a} {t}×{e}" for a, (t, e) in shapes.items()) + ")"
    if (product := sum(t * e for t, e in shapes.values())) and total != product:
        shape += f" × {total // product} seeds"
    return f"etts: {plan.base.name}: {shape} = {_n(total, 'episode')}; {total - to_run} already in the store, {to_run} to run"


def _n(count: int, word: str) -> str:
    return f"{count} {word}{'s' * (count != 1)}"
