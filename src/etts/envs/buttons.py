"""`tabletop_buttons`: press coloured buttons in a given order, a task whose progress only the
history shows.

The table of the `tabletop` env with its bowls as buttons (drawn as rings). The task "press the
red button, then the blue button, then the green button" succeeds when the buttons are pressed in
that order. A press is closing the gripper (open → closed) within `PRESS_RADIUS` of a button's
centre; pressing the expected button advances the sequence, pressing any other button restarts it
(the sequence's first button counts as its first press). A pressed button looks like any other,
so the observation never shows how far the sequence got: only the executed steps do. That makes
it the family where the reasoning verifier's history H_t matters (`etts run sweeps/history`).

Action: (dx, dy, grip), as in `tabletop`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from etts.config import knob
from etts.envs.tabletop import BOWL_RADIUS, COLOURS, TabletopConfig, TabletopEnv, move_phrase
from etts.registry import ENVS
from etts.types import HistoryEntry, Observation, StepResult, TaskSpec

PRESS_RADIUS = 0.6 * BOWL_RADIUS  # a press counts within this distance of a button's centre


@ENVS.register("tabletop_buttons")
@dataclass
class TabletopButtonsConfig(TabletopConfig):
    """Config of the button-sequence env (the `tabletop` knobs, bowls read as buttons).

    Attributes:
        sequence_length: buttons to press in order (the first `sequence_length` of the task's
            buttons; the rest are distractors).
        num_bowls: buttons on the table (at least `sequence_length`).
    """

    num_blocks: int = knob(1, ge=1, le=6)
    num_bowls: int = knob(4, ge=2, le=6, doc="buttons on the table")
    sequence_length: int = knob(3, ge=2, le=6, doc="buttons to press in order")
    max_steps: int = knob(80, ge=1)

    def __post_init__(self) -> None:
        if self.sequence_length > self.num_bowls:
            raise ValueError(f"sequence_length ({self.sequence_length}) must be <= num_bowls ({self.num_bowls})")

    def build(self, **context: Any) -> TabletopButtonsEnv:
        return TabletopButtonsEnv(self)


def instruction_for(sequence: Sequence[str]) -> str:
    """"press the red button, then the blue button, ..." for a sequence of colours."""
    return ", then ".join(f"{'press ' if k == 0 else ''}the {c} button" for k, c in enumerate(sequence))


_SEQ = re.compile(rf"\bthe ({'|'.join(COLOURS)}) button\b")


def sequence_of(instruction: str) -> list[str]:
    """The button colours an instruction names, in order (what a verifier reads from I)."""
    return _SEQ.findall(instruction.lower())


def advance(progress: int, pressed: str, sequence: Sequence[str]) -> int:
    """The sequence's progress after pressing `pressed`: the next button advances it, any other
    button restarts it (at 1 when it is the sequence's first button)."""
    if progress < len(sequence) and pressed == sequence[progress]:
        return progress + 1
    return 1 if pressed == sequence[0] else 0


def pressed_button(gripper: np.ndarray, buttons: Mapping[str, np.ndarray]) -> str | None:
    """The button under the gripper (within `PRESS_RADIUS`), if any."""
    dist, name = min((float(np.linalg.norm(np.asarray(p) - gripper)), b) for b, p in buttons.items())
    return name if dist <= PRESS_RADIUS else None


class TabletopButtonsEnv(TabletopEnv):
    """The button-sequence environment (implements `etts.protocols.Env`)."""

    config: TabletopButtonsConfig

    def __init__(self, config: TabletopButtonsConfig | None = None) -> None:
        self.progress = 0
        super().__init__(config or TabletopButtonsConfig())

    def _sequence(self, k: int) -> list[str]:
        return self._colours_for(k)[1][: self.config.sequence_length]

    def _spec(self, k: int) -> TaskSpec:
        return TaskSpec(name=f"tabletop_buttons/{k}", instruction=instruction_for(self._sequence(k)),
                        max_steps=self.config.max_steps)

    def _task_index(self, task: str) -> int:
        if task in self._by_name:
            return self._by_name[task]
        raise KeyError(f"unknown tabletop_buttons task {task!r} (tasks: {', '.join(self._by_name)})")

    def reset(self, task: str, episode: int, seed: int) -> Observation:
        self.progress = 0
        self._seq = self._sequence(self._task_index(task))
        return super().reset(task, episode, seed)

    def step(self, action: np.ndarray) -> StepResult:
        close = self._move(action)
        assert self._layout is not None
        if close and not self.closed:
            name = pressed_button(self.gripper, self._layout.bowls)
            if name is not None:
                self.progress = advance(self.progress, name, self._seq)
        self.closed = close
        self.t += 1
        success = self.progress >= len(self._seq)
        self._done = success or self.t >= self.config.max_steps
        return StepResult(self._observe(), float(success), self._done, success)

    def _observe(self) -> Observation:
        obs = super()._observe()
        priv = dict(obs.privileged)
        for key in ("target_block", "target_bowl", "held"):
            priv.pop(key, None)
        priv.update(buttons=priv.pop("bowls"), sequence=list(self._seq), progress=self.progress)
        return Observation(images=obs.images, state=obs.state, instruction=obs.instruction, step=obs.step,
                           cameras=obs.cameras, privileged=priv)


def progress_from_history(history: Sequence[HistoryEntry], sequence: Sequence[str], max_delta: float) -> int | None:
    """How far the sequence got, as far as the executed steps in `history` show; None when they
    show nothing (an empty window).

    Replays each executed action on its observation with the env's rule (the gripper's move, a
    press where it closes over a button). A press with nothing before it in the window is taken
    to be the expected one; without any press, the step the executed traces worked on (the most
    frequent, the latest on ties) is where the robot is. A window that reaches back to the
    episode's first step starts from no button pressed. Reads only what the scene and the executed
    pairs show: the env's progress itself is never looked up.
    """
    progress: int | None = 0 if history and history[0].step == 0 else None
    votes: dict[int, float] = {}
    for pos, entry in enumerate(history):
        name = _press(entry, max_delta)
        if name is not None:
            start = progress if progress is not None else max(_index(sequence, name), 0)
            progress = advance(start, name, sequence)
        elif progress is None:
            k = _index(sequence, str(entry.pair.reasoning.fields.get("target")))
            if k >= 0:
                votes[k] = votes.get(k, 0.0) + 1.0 + 1e-3 * pos
    if progress is None and votes:
        progress = max(votes, key=lambda k: votes[k])
    return progress


def _press(entry: HistoryEntry, max_delta: float) -> str | None:
    """The button an executed step pressed, replayed from its observation and action."""
    priv = entry.observation.privileged
    a = np.asarray(entry.pair.action, dtype=np.float64).reshape(-1)
    if a.shape[0] < 3 or a[2] <= 0 or float(np.asarray(entry.observation.state)[2]) > 0:
        return None  # no press: the gripper stays open, or was already closed
    after = np.clip(np.asarray(priv["gripper"]) + np.clip(a[:2], -max_delta, max_delta), 0.0, 1.0)
    return pressed_button(after, priv["buttons"])


def _index(sequence: Sequence[str], name: str) -> int:
    return list(sequence).index(name) if name in sequence else -1


def next_move(obs: Observation, button: str) -> str:
    """The primitive move from the gripper towards `button` ("move left", ..., "stop")."""
    priv = obs.privileged
    return move_phrase(np.asarray(priv["buttons"][button]) - np.asarray(priv["gripper"]))
