"""A connection's episodes: action chunks (per-step policies held), decisions per chunk, and
episode boundaries for clients that never reset."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from etts.engine.strategies import BaseConfig, EttsConfig
from etts.engine.tts_policy import TTSPolicy
from etts.policies.conventions import EpisodeBoundary
from etts.serve.mapping import PRESETS, ObsMapping
from etts.serve.session import Session
from etts.verifiers.scripted import FixedActionVerifier, FixedReasoningVerifier
from tests.conftest import RecordingPolicy

LIBERO = PRESETS["libero"]


def _frame(prompt: str = "pick up the soup", pos: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> dict:
    img = np.arange(16 * 16 * 3, dtype=np.uint8).reshape(16, 16, 3)
    return {"observation/image": img, "observation/wrist_image": img,
            "observation/state": np.array([*pos, 3.1, 0.0, 0.0, 0.04, -0.04]), "prompt": prompt}


class ChunkPolicy(RecordingPolicy):
    """Samples (n, H, D) chunks: a policy with an action-chunk head."""

    horizon: int = 8

    def sample_actions(self, obs, prompt, reasoning, n, rng):  # type: ignore[no-untyped-def]
        return rng.normal(size=(n, self.horizon, self.action_dim))


class PerStepPolicy(RecordingPolicy):
    """Declares one action per observation (as the embedded policy) and records the states it saw."""

    action_horizon = 1

    def __init__(self) -> None:
        super().__init__(action_dim=7)
        self.states: list[np.ndarray] = []

    def sample_actions(self, obs, prompt, reasoning, n, rng):  # type: ignore[no-untyped-def]
        self.states.append(np.array(obs.state))
        a = np.zeros((n, 7))
        a[:, 0], a[:, 6] = 1.0, -1.0  # +x at full speed, gripper open
        return a


def _session(mapping: ObsMapping = LIBERO, policy: RecordingPolicy | None = None, strategy=None) -> Session:
    tts = TTSPolicy(policy or RecordingPolicy(action_dim=7), (strategy or BaseConfig()).build(), seed=3)
    s = Session(tts, mapping)
    s.reset(None, by_client=False)
    return s


def test_a_per_step_action_is_held_over_the_embodiments_chunk() -> None:
    s = _session()
    for k in range(3):
        reply = s.infer(s.observe(_frame()))
        a = reply["actions"]
        assert a.shape == (5, 7) and reply["etts"]["chunk"] == "hold"
        assert (a == a[0]).all()  # the one action, repeated
        assert s.steps == 5 * (k + 1) and reply["etts"]["step"] == 5 * k


def test_a_per_step_policy_fills_libero_chunks_by_rollout_on_the_predicted_state() -> None:
    policy = PerStepPolicy()
    cfg = EttsConfig(interval=5, reasoning_samples=1, action_samples=2, epsilon=0.0)
    tts = TTSPolicy(policy, cfg.build(), FixedReasoningVerifier([0.9]), FixedActionVerifier([0.0, 1.0]), seed=0)
    s = Session(tts, LIBERO)
    s.reset(None, by_client=False)
    assert s.fill == "rollout"
    replies = [s.infer(s.observe(_frame())) for _ in range(3)]
    assert all(r["actions"].shape == (5, 7) and r["etts"]["chunk"] == "rollout" for r in replies)
    # one policy step per row; the state it sees advances by 1.3 cm per unit x action and row
    first_rows = [st for st in policy.states[:5]]
    np.testing.assert_allclose([st[0] for st in first_rows], 0.013 * np.arange(5), atol=1e-6)
    assert s.steps == 15 and tts.t == 15
    # decisions at t = 5 and 10, the first row of the second and third replies, as in `etts run`
    assert [r["etts"]["chunk_modes"][0] for r in replies] == ["base", "greedy", "greedy"]
    assert all(m == "base" for r in replies for m in r["etts"]["chunk_modes"][1:])
    assert replies[1]["etts"]["is_decision_step"] and replies[1]["etts"]["step"] == 5


def test_hold_fills_a_per_step_policys_chunk_with_its_action_when_chosen() -> None:
    s = _session(replace(LIBERO, chunk_fill="hold"), policy=PerStepPolicy())
    reply = s.infer(s.observe(_frame()))
    assert reply["etts"]["chunk"] == "hold" and (reply["actions"] == reply["actions"][0]).all()
    assert s.policy.t == 5


def test_a_policy_chunk_long_enough_is_sent_as_the_policy_made_it() -> None:
    s = _session(policy=ChunkPolicy(action_dim=7))
    reply = s.infer(s.observe(_frame()))
    assert reply["actions"].shape == (8, 7) and reply["etts"]["chunk"] == "policy"
    assert len({tuple(r) for r in reply["actions"]}) == 8


def test_etts_decides_once_per_chunk_and_verifies_the_held_action() -> None:
    # Δ = 10 control steps, chunks of 5: replies covering steps [10, 15), [20, 25) are decisions.
    cfg = EttsConfig(interval=10, reasoning_samples=2, action_samples=3, epsilon=0.0)
    policy = RecordingPolicy(action_dim=7)
    tts = TTSPolicy(policy, cfg.build(), FixedReasoningVerifier([0.9]), FixedActionVerifier([0.0, 2.0, 1.0]), seed=0)
    s = Session(tts, LIBERO)
    s.reset(None, by_client=False)
    flags = []
    for _ in range(5):
        reply = s.infer(s.observe(_frame()))
        e = reply["etts"]
        flags.append(e["is_decision_step"])
        if e["is_decision_step"]:
            assert e["num_candidates"] == 3 and e["executed"] == 1  # the action verifier's argmax
            np.testing.assert_array_equal(reply["actions"], np.repeat(tts.last_record.decision.action[None], 5, 0))
    assert flags == [False, False, True, False, True]


def test_a_new_prompt_or_a_state_jump_starts_an_episode() -> None:
    policy = RecordingPolicy(action_dim=7)
    s = _session(policy=policy)
    s.infer(s.observe(_frame()))
    s.infer(s.observe(_frame(pos=(0.02, 0.0, 1.0))))  # a chunk's worth of motion: same episode
    assert (s.episodes, s.steps, s.new_episode) == (1, 10, None)
    s.infer(s.observe(_frame(pos=(0.3, 0.0, 1.0))))  # back at a start pose: a new episode
    assert (s.episodes, s.steps, s.new_episode, s.last_steps) == (2, 5, "state_jump", 10)
    reply = s.infer(s.observe(_frame("pick up the milk", pos=(0.3, 0.0, 1.0))))
    assert (s.episodes, reply["etts"]["step"], reply["etts"]["new_episode"]) == (3, 0, "prompt")
    assert policy.resets == 3
    seeds = set()
    for _ in range(2):  # automatic episodes get their own seeds, derived from the config's
        s.observe(_frame(str(len(seeds))))
        seeds.add(int(s.policy.rng.integers(2**62)))
    assert len(seeds) == 2


def test_explicit_resets_win_over_detected_boundaries() -> None:
    s = _session()
    s.infer(s.observe(_frame()))
    s.reset(7)  # the client manages episodes from now on
    s.infer(s.observe(_frame()))
    s.infer(s.observe(_frame("another task", pos=(0.5, 0.5, 0.5))))
    assert (s.episodes, s.steps, s.new_episode) == (2, 10, None)


@pytest.mark.parametrize("episodes", [EpisodeBoundary(prompt=False, state_jump=0.0)])
def test_boundaries_off(episodes: EpisodeBoundary) -> None:
    s = _session(replace(LIBERO, episodes=episodes))
    s.infer(s.observe(_frame()))
    s.infer(s.observe(_frame("another task", pos=(0.5, 0.5, 0.5))))
    assert (s.episodes, s.steps) == (1, 10)


class HeadPolicy(PerStepPolicy):
    """A per-step policy with a chunk head: rows 1.. are the first action plus 0.1 k."""

    def __init__(self) -> None:
        super().__init__()
        self.chunk_calls: list[tuple[str, str | None, np.ndarray]] = []

    def sample_chunk(self, obs, prompt, reasoning, first, horizon, rng):  # type: ignore[no-untyped-def]
        self.chunk_calls.append((reasoning.text, prompt.feedback, np.array(first)))
        return np.asarray(first)[None] + 0.1 * np.arange(horizon)[:, None]


def test_head_fill_decides_the_first_action_once_per_chunk_and_the_head_completes_it() -> None:
    policy = HeadPolicy()
    cfg = EttsConfig(interval=5, reasoning_samples=2, action_samples=3, epsilon=0.0)
    tts = TTSPolicy(policy, cfg.build(), FixedReasoningVerifier([0.9]), FixedActionVerifier([0.0, 2.0, 1.0]), seed=0)
    s = Session(tts, replace(LIBERO, chunk_fill="head"))
    s.reset(None, by_client=False)
    assert s.fill == "head"
    replies = [s.infer(s.observe(_frame())) for _ in range(3)]
    assert [r["etts"]["chunk"] for r in replies] == ["head"] * 3
    assert [r["etts"]["is_decision_step"] for r in replies] == [False, True, True]  # t = 0, 5, 10
    assert [r["etts"]["chunk_modes"] for r in replies] == [["base"], ["greedy"], ["greedy"]]
    assert s.steps == 15 and tts.t == 15 and len(policy.chunk_calls) == 3
    last = tts.last_record.decision
    assert last.executed == 1 and policy.chunk_calls[-1][0] == last.pair.reasoning.text
    a = replies[-1]["actions"]
    assert a.shape == (5, 7)
    np.testing.assert_array_equal(a[0], last.action)  # the verifiers' choice, then the head's rows
    np.testing.assert_allclose(a[1:] - a[0], 0.1 * np.arange(1, 5)[:, None] * np.ones(7))
    # every state the policy saw is the received one: no rollout
    assert all(np.allclose(st, policy.states[0]) for st in policy.states)


def test_head_fill_with_the_embedded_policy_and_its_chunk_head(tmp_path) -> None:
    from etts.models.checkpoint import random_model, save_model
    from etts.models.chunk_head import for_policy, save_chunk_head, weights_digest
    from etts.models.vocab import Vocab
    from etts.policies.embedded import EmbeddedECoTConfig
    from etts.serve.build import load_head
    from tests.models import synthetic

    model = random_model(Vocab.from_labels(synthetic.steps().labels), seed=1, **synthetic.SMALL)
    folder = save_model(model, tmp_path / "model")
    head = for_policy(model, horizon=5, hidden=16)
    head.config.policy_digest = weights_digest(folder)
    save_chunk_head(head, folder)

    def replies(seed: int) -> list[np.ndarray]:
        policy = EmbeddedECoTConfig(checkpoint=str(folder)).build()
        load_head(policy, 5)
        s = Session(TTSPolicy(policy, BaseConfig().build(), seed=seed), replace(LIBERO, chunk_fill="head"))
        s.reset(None, by_client=False)
        out = [s.infer(s.observe(_frame(synthetic.INSTRUCTION))) for _ in range(2)]
        assert all(r["etts"]["chunk"] == "head" for r in out)
        np.testing.assert_array_equal(out[-1]["actions"][0], s.policy.last_record.decision.action)
        return [r["actions"] for r in out]

    a, b, c = replies(0), replies(0), replies(1)
    assert all(x.shape == (5, 7) and np.abs(x).max() <= 1 for x in a)
    assert all((x == y).all() for x, y in zip(a, b, strict=True))  # seeded
    assert any((x != y).any() for x, y in zip(a, c, strict=True))


def test_head_fill_without_a_chunk_head_is_a_config_error() -> None:
    from etts.config import ConfigError
    from etts.serve.build import load_head

    with pytest.raises(ConfigError, match="has no chunk head; use --chunk-fill rollout or hold"):
        load_head(PerStepPolicy(), 5)


class CountingEnv:
    """An env that only counts control steps (what the runner's step loop is checked against)."""

    def __init__(self, limit: int) -> None:
        self.limit, self.t = limit, 0

    def tasks(self):  # type: ignore[no-untyped-def]
        from etts.types import TaskSpec

        return [TaskSpec(name="count", instruction="pick up the soup", max_steps=self.limit)]

    def _obs(self):  # type: ignore[no-untyped-def]
        from etts.types import Observation

        img = np.zeros((16, 16, 3), dtype=np.uint8)
        return Observation(images={"agentview": img, "wrist": img}, state=np.zeros(8), instruction="pick up the soup",
                           step=self.t)

    def reset(self, task, episode, seed):  # type: ignore[no-untyped-def]
        self.t = 0
        return self._obs()

    def step(self, action):  # type: ignore[no-untyped-def]
        from etts.types import StepResult

        self.t += 1
        return StepResult(self._obs(), 0.0, self.t >= self.limit, False)

    def close(self) -> None:
        pass


def _chunked_tts(horizon: int, declared: bool) -> TTSPolicy:
    policy = ChunkPolicy(action_dim=7)
    policy.horizon = horizon
    if declared:
        policy.action_horizon = horizon  # type: ignore[attr-defined]
    cfg = EttsConfig(interval=10, reasoning_samples=2, action_samples=2, epsilon=0.0)
    return TTSPolicy(policy, cfg.build(), FixedReasoningVerifier([0.9]), FixedActionVerifier([1.0]), seed=0)


@pytest.mark.parametrize("declared", [True, False])
def test_run_and_serve_verify_a_chunked_policy_at_the_same_control_steps(declared: bool) -> None:
    """Δ counts control steps in both: with chunks of 4 and Δ = 10, the calls covering steps 10,
    20, 30, ... are decisions (at steps 8, 20, 28, 40), in `etts run`'s loop and in `etts serve`."""
    from etts.eval.runner import run_episode
    from etts.eval.store.results import EpisodeKey

    env = CountingEnv(limit=48)
    spec = env.tasks()[0]
    result = run_episode(env, _chunked_tts(4, declared), EpisodeKey("etts", spec.name, 0, 42), spec, 0, None)
    assert result.status == "ok" and result.steps == 48
    run_steps = [d["step"] for d in result.decisions if d["is_decision_step"]]
    assert run_steps == [8, 20, 28, 40]

    tts = _chunked_tts(4, declared)
    s = Session(tts, replace(LIBERO, action_chunk=4))
    s.reset(None, by_client=False)
    served = []
    for k in range(12):
        reply = s.infer(s.observe(_frame()))
        assert reply["actions"].shape == (4, 7)
        if reply["etts"]["is_decision_step"]:
            served.append(4 * k)
    assert served == run_steps


class PointEnv(CountingEnv):
    """A point whose state (x, y, gripper) integrates the action's (dx, dy) with gain 0.5."""

    def reset(self, task, episode, seed):  # type: ignore[no-untyped-def]
        self.pos = np.zeros(3)
        return super().reset(task, episode, seed)

    def _obs(self):  # type: ignore[no-untyped-def]
        obs = super()._obs()
        return replace(obs, state=np.array(getattr(self, "pos", np.zeros(3)), dtype=np.float32))

    def step(self, action):  # type: ignore[no-untyped-def]
        self.pos = self.pos + 0.5 * np.array([action[0], action[1], 0.0])
        return super().step(action)


class StateReadingPolicy(RecordingPolicy):
    """Per-step actions towards (1, 1) from the observed state, plus sampling noise."""

    action_horizon = 1

    def sample_actions(self, obs, prompt, reasoning, n, rng):  # type: ignore[no-untyped-def]
        a = np.zeros((n, 3))
        a[:, :2] = (1.0 - np.asarray(obs.state)[:2]) + rng.normal(0, 0.1, size=(n, 2))
        return a


@pytest.mark.parametrize("fill", ["rollout", "hold"])
def test_etts_run_replan_executes_the_chunks_etts_serve_sends(fill: str) -> None:
    """`etts run --replan 4` and a served client replanning every 4 steps get the same chunks and
    verify at the same control steps: both fill through `etts.engine.chunks`."""
    from etts.engine.chunks import resolve_fill
    from etts.eval.runner import Chunking, episode_seeds, run_episode
    from etts.eval.store.results import EpisodeKey
    from etts.policies.conventions import ChunkRollout

    model = ChunkRollout(state_dims=[0, 1], action_dims=[0, 1], gain=0.5)

    def tts() -> TTSPolicy:
        cfg = EttsConfig(interval=3, reasoning_samples=2, action_samples=3, epsilon=0.0)
        return TTSPolicy(StateReadingPolicy(action_dim=3), cfg.build(), FixedReasoningVerifier([0.9]),
                         FixedActionVerifier([0.0, 2.0, 1.0]), seed=0)

    assert resolve_fill(fill, 4, StateReadingPolicy(), model.advance) == fill
    env = PointEnv(limit=24)
    spec = env.tasks()[0]
    executed: list[np.ndarray] = []
    original = env.step
    env.step = lambda a: (executed.append(np.array(a)), original(a))[1]  # type: ignore[method-assign]
    res = run_episode(env, tts(), EpisodeKey("etts", spec.name, 0, 42), spec, 0, None,
                      chunking=Chunking(4, fill, model.advance))  # type: ignore[arg-type]
    assert res.status == "ok" and res.steps == 24, res.error
    run_decisions = [d["step"] for d in res.decisions if d["is_decision_step"]]

    mapping = replace(LIBERO, action_chunk=4, chunk_fill=fill, rollout=model)
    served = tts()
    served.reset(episode_seeds(42, 0, 0)[1])  # the runner's policy seed of this episode
    s = Session(served, mapping, auto_episodes=False)
    env2 = PointEnv(limit=24)
    obs = env2.reset(spec.name, 0, 0)
    sent: list[np.ndarray] = []
    served_decisions: list[int] = []
    for _ in range(6):
        reply = s.infer(obs)
        e = reply["etts"]
        assert e["chunk"] == fill and reply["actions"].shape == (4, 3)
        served_decisions += [obs.step + r for r, m in enumerate(e["chunk_modes"]) if m != "base"]
        for a in reply["actions"]:
            sent.append(a)
            obs = env2.step(a).observation
    np.testing.assert_allclose(np.stack(sent), np.stack(executed))
    assert run_decisions == served_decisions and len(run_decisions) >= 6
