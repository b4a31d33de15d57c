"""The runner stores an env's per-episode outcome (`StepResult.info["episode_info"]`) with the episode."""

from __future__ import annotations

import numpy as np

from etts.engine.strategies import BaseConfig
from etts.engine.tts_policy import TTSPolicy
from etts.eval.runner import run_episode
from etts.eval.store.results import EpisodeKey
from etts.types import Observation, Reasoning, StepResult, TaskSpec

SPEC = TaskSpec("t", "do it", max_steps=3, num_episodes=1, info={"layout": "a"})


class _Env:
    """Three steps; the grasp happens at step 2 and the env says so in every later step's info."""

    def __init__(self) -> None:
        self.n = 0

    def tasks(self):
        return [SPEC]

    def _obs(self):
        return Observation(images={"cam": np.zeros((4, 4, 3), np.uint8)}, state=np.zeros(2, np.float32),
                           instruction="do it", step=self.n)

    def reset(self, task, episode, seed):
        self.n = 0
        return self._obs()

    def step(self, action):
        self.n += 1
        info = {"episode_info": {"partial_success": self.n >= 2}} if self.n > 1 else {}
        return StepResult(self._obs(), 0.0, self.n >= 3, False, info)

    def close(self):
        pass


class _Policy:
    def reset(self):
        pass

    def sample_reasoning(self, obs, prompt, n, rng):
        return [Reasoning(text="go")] * n

    def sample_actions(self, obs, prompt, reasoning, n, rng):
        return np.zeros((n, 7))


def test_the_last_episode_info_is_stored_with_the_tasks_info():
    tts = TTSPolicy(_Policy(), BaseConfig().build(), None, None, None, seed=0)
    res = run_episode(_Env(), tts, EpisodeKey("a", "t", 0, 1), SPEC, 0, None)
    assert res.status == "ok", res.error
    assert res.info == {"layout": "a", "partial_success": True}
