"""Contract tests over every registered verifier and advisor that builds offline without arguments."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from etts.envs.buttons import TabletopButtonsEnv
from etts.envs.tabletop import TabletopEnv
from etts.policies.buttons import TabletopButtonsScriptedPolicy
from etts.policies.tabletop import TabletopScriptedPolicy
from etts.protocols import ActionVerifier, FeedbackAdvisor, ReasoningVerifier
from etts.registry import ACTION_VERIFIERS, ADVISORS, REASONING_VERIFIERS
from etts.types import JointPair, Prompt, Rejected

OFFLINE = {"none", "fixed", "tabletop_oracle", "buttons_oracle"}  # model-backed ones have contract tests of their own


@functools.cache
def _scene(env_name: str):  # type: ignore[no-untyped-def]
    if env_name == "tabletop_buttons":
        env, pol = TabletopButtonsEnv(), TabletopButtonsScriptedPolicy()
    else:
        env, pol = TabletopEnv(), TabletopScriptedPolicy()
    obs = env.reset(env.tasks()[0].name, 0, 0)
    rng = np.random.default_rng(0)
    rs = pol.sample_reasoning(obs, Prompt(obs.instruction), 4, rng)
    acts = pol.sample_actions(obs, Prompt(obs.instruction), rs[0], 6, rng)
    return obs, rs, acts


@pytest.fixture
def scene(name):  # type: ignore[no-untyped-def]
    """The scene a backend judges: the button-sequence env for its judges, else the tabletop."""
    return _scene("tabletop_buttons" if name.startswith("buttons") else "tabletop")


@pytest.mark.parametrize("name", sorted(OFFLINE & set(REASONING_VERIFIERS.names())))
def test_reasoning_verifier_contract(name, scene):
    obs, rs, _ = scene
    v = REASONING_VERIFIERS.get(name)().build()
    if v is None:
        assert name == "none"
        return
    assert isinstance(v, ReasoningVerifier)
    s = v.score(obs, obs.instruction, rs, ())
    assert s.shape == (4,) and np.all((s >= 0) & (s <= 1))


@pytest.mark.parametrize("name", sorted(OFFLINE & set(ACTION_VERIFIERS.names())))
def test_action_verifier_contract(name, scene):
    obs, rs, acts = scene
    v = ACTION_VERIFIERS.get(name)().build()
    if v is None:
        assert name == "none"
        return
    assert isinstance(v, ActionVerifier)
    s = v.score(obs, obs.instruction, rs[0], acts)
    assert s.shape == (6,) and np.all(np.isfinite(s))
    np.testing.assert_array_equal(s, ACTION_VERIFIERS.get(name)().build().score(obs, obs.instruction, rs[0], acts))


@pytest.mark.parametrize("name", sorted(OFFLINE & set(ADVISORS.names())))
def test_advisor_contract(name, scene):
    obs, rs, acts = scene
    a = ADVISORS.get(name)().build()
    if a is None:
        assert name == "none"
        return
    assert isinstance(a, FeedbackAdvisor)
    text = a.feedback(Rejected(obs, obs.instruction, JointPair(rs[0], acts[0], 1, 0), 0.2, -1.0, ()))
    assert isinstance(text, str) and text.strip()


def test_oracle_prefers_correct_reasoning():
    obs, _, _ = _scene("tabletop")
    pol = TabletopScriptedPolicy()
    rs = pol.sample_reasoning(obs, Prompt(obs.instruction), 200, np.random.default_rng(1))
    v = REASONING_VERIFIERS.get("tabletop_oracle")(noise=0.0).build()
    s = v.score(obs, obs.instruction, rs, ())
    right = np.array([r.fields["target_object"] == obs.privileged["target_block"] for r in rs])
    assert s[right].min() > s[~right].max()


@pytest.mark.parametrize("registry,name", [(r, n) for r in (REASONING_VERIFIERS, ADVISORS) for n in sorted(OFFLINE & set(r.names()))])
def test_a_config_says_whether_its_component_reads_the_history(registry, name):
    """`reads_history()` (what `etts config --explain` shows) is the built component's `uses_history`."""
    cfg = registry.get(name)()
    built = cfg.build()
    assert cfg.reads_history() == (False if built is None else bool(getattr(built, "uses_history", True)))
