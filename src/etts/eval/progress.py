"""The run's progress display: a bar with ETA, and a line with the running success rate per arm."""

from __future__ import annotations

import shutil
import sys
import time
from collections import Counter
from typing import Any

from etts.eval.store import EpisodeResult


class Progress:
    """tqdm bar (episodes done, rate, ETA, errors) plus a status line `arm s/n` per arm.

    Args:
        total: episodes to run.
        arms: arm names in display order.
        enabled: when False (or nothing to run) nothing is drawn.
    """

    def __init__(self, total: int, arms: list[str], enabled: bool = True) -> None:
        self.arms = arms
        self.wins: Counter[str] = Counter()
        self.seen: Counter[str] = Counter()
        self.errors = 0
        self._bar: Any = None
        self._line: Any = None
        self._last = 0.0
        if enabled and total > 0:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc="episodes", unit="ep", file=sys.stderr, dynamic_ncols=True,
                             mininterval=0.5)
            self._line = tqdm(total=0, position=1, bar_format="{desc}", file=sys.stderr, leave=True)

    def status(self) -> str:
        """`SR arm s/n ...` for the arms seen so far, in plan order."""
        parts = [f"{a} {self.wins[a]}/{self.seen[a]}" for a in self.arms if self.seen[a]]
        return "SR  " + "  ".join(parts)

    def update(self, res: EpisodeResult) -> None:
        arm = res.key.arm
        self.seen[arm] += 1
        self.wins[arm] += int(res.success and res.status == "ok")
        self.errors += int(res.status != "ok")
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
        if self._bar is not None:
            self._line.set_description_str(self.status())
            self._bar.close()
            self._line.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
