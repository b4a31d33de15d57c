"""The history buffer H_t: a sliding window of the last K executed pairs and observations."""

from __future__ import annotations

from collections import deque

from etts.types import HistoryEntry, JointPair, Observation


class HistoryBuffer:
    """Holds at most `size` entries, oldest first; `size=0` keeps nothing.

    Args:
        size: the window K.
    """

    def __init__(self, size: int) -> None:
        if size < 0:
            raise ValueError(f"history size must be >= 0, got {size}")
        self.size = size
        self._buf: deque[HistoryEntry] = deque(maxlen=size) if size > 0 else deque(maxlen=0)

    def push(self, pair: JointPair, observation: Observation, step: int) -> None:
        """Appends an executed pair; the oldest entry drops out when the window is full."""
        if self.size > 0:
            self._buf.append(HistoryEntry(pair=pair, observation=observation, step=step))

    def entries(self) -> tuple[HistoryEntry, ...]:
        """The current window, oldest first."""
        return tuple(self._buf)

    def clear(self) -> None:
        self._buf.clear()

    def __len__(self) -> int:
        return len(self._buf)
