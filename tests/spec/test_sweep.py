"""`sweep:` expansion into arms, and the bundled sweep presets."""

from __future__ import annotations

import pytest

from etts.config import BUNDLED_DIR, ConfigError
from etts.spec.plan import load_plan
from etts.spec.sweep import expand_sweep


def test_scalar_axes_form_a_grid_in_key_order():
    pts = expand_sweep({"strategy.epsilon": [0.1, 0.2], "strategy.history": [1, 3, 5]})
    assert [p.label for p in pts][:4] == ["epsilon=0.1,history=1", "epsilon=0.1,history=3",
                                          "epsilon=0.1,history=5", "epsilon=0.2,history=1"]
    assert len(pts) == 6
    assert pts[-1].overrides == {"strategy.epsilon": 0.2, "strategy.history": 5}
    assert pts[-1].values == {"epsilon": 0.2, "history": 5}


def test_mapping_axis_sets_keys_together():
    pts = expand_sweep({"ratio": [{"strategy.reasoning_samples": 10, "strategy.action_samples": 50},
                                  {"strategy.reasoning_samples": 30, "strategy.action_samples": 30}]})
    assert [p.label for p in pts] == ["ratio=10/50", "ratio=30/30"]
    assert pts[0].overrides == {"strategy.reasoning_samples": 10, "strategy.action_samples": 50}
    assert expand_sweep({})[0].label == ""


@pytest.mark.parametrize(
    ("sweep", "message"),
    [
        ({"strategy.epsilon": []}, "non-empty list"),
        ({"strategy.epsilon": 0.1}, "non-empty list"),
        ({"epsilon": [0.1]}, "dotted config key"),
        ({"r": [{"strategy.history": 1}, 3]}, "every value is a mapping"),
        ({"strategy.history": [1], "verifier.history": [2]}, "short name"),
    ],
)
def test_bad_sweeps_are_refused(sweep, message):
    with pytest.raises(ConfigError, match=message):
        expand_sweep(sweep)


def test_load_plan_expands_arm_sweeps_and_validates_each_point(tmp_path):
    cfg = tmp_path / "s.yaml"
    cfg.write_text(
        "include: tabletop.yaml\nbaseline: base\n"
        "arms:\n  - {name: base, include: [strategies/base.yaml]}\n"
        "  - {name: etts, include: [strategies/etts.yaml], sweep: {strategy.epsilon: [0.0, 0.3]}}\n"
    )
    plan = load_plan(cfg)
    assert list(plan.arms) == ["base", "etts[epsilon=0]", "etts[epsilon=0.3]"]
    assert plan.arms["etts[epsilon=0.3]"].strategy.epsilon == 0.3
    assert plan.arms["etts[epsilon=0]"].strategy.interval == 2  # all_arms still applies
    assert plan.meta["etts[epsilon=0.3]"].group == "sweep" and plan.meta["etts[epsilon=0.3]"].family == "etts"
    assert plan.meta["etts[epsilon=0.3]"].sweep == {"epsilon": 0.3}
    assert plan.baseline == "base"
    cfg.write_text(cfg.read_text().replace("[0.0, 0.3]", "[0.2, 1.5]"))
    with pytest.raises(ConfigError, match=r"arm 'etts'.*strategy.epsilon must be in \[0, 1\], got 1.5"):
        load_plan(cfg)


def test_top_level_sweep_expands_the_single_arm():
    plan = load_plan("tabletop", ["sweep={strategy.history: [1, 10]}"])
    assert list(plan.arms) == ["etts[history=1]", "etts[history=10]"]
    assert plan.arms["etts[history=10]"].strategy.history == 10


def test_unknown_baseline_is_an_error():
    with pytest.raises(ConfigError, match="baseline: no arm named 'nope'"):
        load_plan("tabletop_table", ["baseline=nope"])


def test_default_groups_and_reference():
    plan = load_plan("tabletop_table")
    assert plan.meta["wo_feedback"].group == "ablation" and plan.meta["robomonkey"].group == "method"
    assert plan.baseline == "base" and plan.reference == "etts"


@pytest.mark.parametrize("name", sorted(p.stem for p in (BUNDLED_DIR / "sweeps").glob("*.yaml")))
def test_bundled_sweep_presets_load(name):
    plan = load_plan(f"sweeps/{name}")
    swept = [a for a, m in plan.meta.items() if m.group == "sweep"]
    assert "base" in plan.arms and len(swept) >= 5
    assert len({plan.meta[a].family for a in swept}) == 1


def test_ratio_preset_is_a_fixed_budget_of_60():
    plan = load_plan("sweeps/ratio")
    budgets = {c.strategy.reasoning_samples + c.strategy.action_samples for a, c in plan.arms.items() if a != "base"}
    assert budgets == {60}


def test_only_keeps_the_named_arms_in_config_order(tmp_path):
    plan = load_plan("tabletop_table", only=["etts", "base", "robomonkey"])
    assert list(plan.arms) == ["base", "robomonkey", "etts"]
    assert set(plan.meta) == set(plan.arms) and plan.baseline == "base" and plan.reference == "etts"
    full = load_plan("tabletop_table")
    assert all(plan.arms[a] == full.arms[a] for a in plan.arms)  # the same arm configs as the whole preset
    assert plan.positions == {a: full.positions[a] for a in plan.arms} and plan.positions["etts"] == 9
    # the whole config's reference is kept when its arm is not selected (one store, one reference)
    assert load_plan("tabletop_table", only=["base", "wo_history", "wo_feedback"]).reference == "etts"


def test_only_selects_a_sweep_by_its_family_name():
    plan = load_plan("sweeps/epsilon", only=["base", "etts"])
    full = load_plan("sweeps/epsilon")
    assert list(plan.arms) == list(full.arms)
    assert load_plan("sweeps/epsilon", only=["base"]).arms.keys() == {"base"}
    # --set warnings name sweep families; they survive the selection
    shadow = ["strategy.reasoning_samples=3"]
    assert load_plan("sweeps/epsilon", shadow, only=["base", "etts"]).shadowed == load_plan("sweeps/epsilon", shadow).shadowed
    with pytest.raises(ConfigError, match=r"no arm named 'eps'.*sweeps \(all their points\): etts"):
        load_plan("sweeps/epsilon", only=["base", "eps"])


@pytest.mark.parametrize(
    ("only", "message"),
    [
        (["base", "etts", "nope"], r"arms: no arm named 'nope' \(arms: base, best_of_n"),
        (["etts"], r"baseline: the config's baseline arm 'base' is not among the selected arms \(etts\)"),
        ([], "select at least one arm"),
    ],
)
def test_only_refuses_unknown_arms_and_a_dropped_baseline(only, message):
    with pytest.raises(ConfigError, match=message):
        load_plan("tabletop_table", ["baseline=base"], only=only)
    # an implicit baseline (the config's `base`) must be selected too
    with pytest.raises(ConfigError, match=r"baseline arm 'base' is not among the selected arms \(robomonkey, etts\)"):
        load_plan("tabletop_table", only=["etts", "robomonkey"])
    assert list(load_plan("tabletop_table", ["baseline=etts"], only=["etts"]).arms) == ["etts"]


def test_only_validates_just_the_selected_arms():
    over = ["baseline=etts", "all_arms.strategy.epsilon=0.3"]  # `base` has no epsilon
    with pytest.raises(ConfigError, match=r"arm 'base': unknown key 'strategy.epsilon'"):
        load_plan("tabletop_table", over)
    plan = load_plan("tabletop_table", over, only=["etts", "wo_history"])
    assert list(plan.arms) == ["wo_history", "etts"] and plan.arms["etts"].strategy.epsilon == 0.3
