"""Typed configs: validation errors name the key and what is allowed; YAML includes and overrides."""

from __future__ import annotations

import pytest

from etts.config import ConfigError, load_yaml, parse, parse_override, set_dotted, to_dict
from etts.engine.strategies import EttsConfig
from etts.spec.plan import RunConfig, load_plan


def plan(tmp_path, text, overrides=()):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return load_plan(p, list(overrides))


BASE = "env: tabletop\npolicy: tabletop_scripted\n"


def _changed(a, b) -> set[str]:
    """The keys of config `a` whose values differ in config `b` (both as plain dicts)."""
    x, y = to_dict(a), to_dict(b)
    return {k for k in x if x[k] != y.get(k)}


def test_range_error_names_key(tmp_path):
    with pytest.raises(ConfigError, match=r"strategy\.epsilon must be in \[0, 1\], got 1.5"):
        plan(tmp_path, BASE + "strategy: {type: etts, epsilon: 1.5}\n")


def test_unknown_strategy_suggests(tmp_path):
    with pytest.raises(ConfigError, match="unknown strategy 'etss'; did you mean 'etts'"):
        plan(tmp_path, BASE + "strategy: {type: etss}\n")


def test_unknown_key_suggests_and_lists(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown key 'strategy.epsilonn'; did you mean 'strategy.epsilon'"):
        plan(tmp_path, BASE + "strategy: {type: etts, epsilonn: 0.1}\n")


def test_literal_lists_allowed(tmp_path):
    with pytest.raises(ConfigError, match=r"strategy.normalizer must be one of 'sigmoid', 'softmax', 'minmax', 'rank'"):
        plan(tmp_path, BASE + "strategy: {type: etts, normalizer: zscore}\n")


def test_type_errors(tmp_path):
    with pytest.raises(ConfigError, match="strategy.action_samples must be an integer, got 'many'"):
        plan(tmp_path, BASE + "strategy: {type: etts, action_samples: many}\n")
    with pytest.raises(ConfigError, match="strategy.feedback must be true or false"):
        plan(tmp_path, BASE + "strategy: {type: etts, feedback: 3}\n")
    with pytest.raises(ConfigError, match="missing required key 'policy'"):
        plan(tmp_path, "env: tabletop\n")


def test_override_errors_in_arms_name_the_arm(tmp_path):
    text = BASE + "arms:\n  - {name: a, set: {strategy.epsilon: 2.0}}\n"
    with pytest.raises(ConfigError, match=r"arm 'a': strategy.epsilon must be in \[0, 1\], got 2"):
        plan(tmp_path, text)


def test_dotted_overrides(tmp_path):
    p = plan(tmp_path, BASE, ["strategy.epsilon=0.2", "strategy.feedback=false", "episodes=3"])
    s = p.arms["etts"].strategy
    assert isinstance(s, EttsConfig) and s.epsilon == 0.2 and s.feedback is False and p.base.episodes == 3


def test_type_change_replaces_section(tmp_path):
    p = plan(tmp_path, BASE + "strategy: {type: etts, epsilon: 0.3}\n", ["strategy.type=base"])
    assert p.arms["base"].strategy.type == "base"


def test_include_and_arm_presets():
    p = load_plan("tabletop_table")
    assert list(p.arms)[:3] == ["base", "best_of_n", "robomonkey"]
    e = p.arms["etts"].strategy
    assert (e.interval, e.epsilon, e.threshold, e.action_samples, e.reasoning_samples, e.history) == (
        2, 0.1, 0.4, 20, 20, 3)  # paper defaults; Δ overridden to 2 for tabletop by all_arms
    assert p.arms["etts"].seed == 42
    assert p.arms["wo_feedback"].strategy.feedback is False
    assert p.arms["wo_history"].strategy.history == 0
    assert p.arms["best_of_n"].strategy.samples == 15
    rm = p.arms["robomonkey"].strategy
    assert (rm.initial_samples, rm.resamples) == (2, 10)


def test_paper_preset_values():
    raw = load_yaml("strategies/etts")
    s = parse(EttsConfig, {k: v for k, v in raw["strategy"].items() if k != "type"}, "strategy")
    assert (s.interval, s.epsilon, s.threshold, s.action_samples, s.reasoning_samples, s.history) == (10, 0.1, 0.4, 20, 20, 3)
    assert raw["seed"] == 42
    assert s.epsilon_scope == "batch"  # Algorithm 1: u drawn at every batch


def test_a_verifier_history_that_differs_from_k_is_an_error_naming_both_keys(tmp_path):
    text = BASE + "verifier: {type: vlm, history: 2}\nstrategy: {type: etts, history: 3}\n"
    with pytest.raises(ConfigError, match=r"verifier\.history \(2\) and strategy\.history \(3\) disagree"):
        plan(tmp_path, text)
    same = plan(tmp_path, BASE + "verifier: {type: vlm, history: 3}\nstrategy: {type: etts, history: 3}\n")
    assert next(iter(same.arms.values())).strategy.history == 3
    unset = plan(tmp_path, BASE + "verifier: {type: vlm}\nstrategy: {type: etts, history: 3}\n")
    assert next(iter(unset.arms.values())).verifier.history is None  # K comes from the strategy alone
    # the baselines keep no history: a component's K does not conflict with them
    plan(tmp_path, BASE + "verifier: {type: vlm, history: 2}\nstrategy: {type: best_of_n}\n")
    # an arm's sweep over K reaches the error too, naming the arm
    with pytest.raises(ConfigError, match=r"arm 'etts'.*verifier\.history \(3\) and strategy\.history \(1\)"):
        plan(tmp_path, BASE + "verifier: {type: vlm, history: 3}\narms:\n  - {name: etts, include: [strategies/etts.yaml],"
             " sweep: {strategy.history: [1, 3]}}\n")


def test_ablations_only_change_etts_knobs():
    base = load_yaml("strategies/etts")
    for name, knob_, value in [("wo_feedback", "feedback", False), ("wo_reasoning_scaling", "reasoning_samples", 1),
                               ("wo_action_scaling", "action_samples", 1), ("wo_joint_scoring", "joint_scoring", False),
                               ("wo_history", "history", 0), ("wo_epsilon_greedy", "epsilon", 0.0)]:
        ab = load_yaml(f"ablations/{name}")
        assert ab["strategy"]["type"] == "etts"
        diff = {k for k in ab["strategy"] if ab["strategy"][k] != base["strategy"].get(k)}
        assert diff == {knob_} and ab["strategy"][knob_] == value


def test_missing_config_suggests():
    with pytest.raises(ConfigError, match="did you mean 'default'"):
        load_yaml("defualt")


def test_include_cycle(tmp_path):
    (tmp_path / "a.yaml").write_text("include: b.yaml\n")
    (tmp_path / "b.yaml").write_text("include: a.yaml\n")
    with pytest.raises(ConfigError, match="include cycle"):
        load_yaml(tmp_path / "a.yaml")


def test_parse_override_values():
    assert parse_override("a.b=0.5") == ("a.b", 0.5)
    assert parse_override("--x=[1, 2]") == ("x", [1, 2])
    assert parse_override("x=hello") == ("x", "hello")
    with pytest.raises(ConfigError):
        parse_override("novalue")
    assert set_dotted({"a": {"b": 1, "c": 2}}, "a.b", 3) == {"a": {"b": 3, "c": 2}}


def test_round_trip(tmp_path):
    cfg = load_plan("tabletop_table").arms["etts"]
    again = parse(RunConfig, to_dict(cfg))
    assert to_dict(again) == to_dict(cfg)


def test_libero_object_default_is_the_embedded_libero_object_run():
    p = load_plan("libero_object_default")
    assert list(p.arms) == ["base", "base_greedy", "best_of_n", "robomonkey", "etts"]
    assert p.arms["base_greedy"].policy.reasoning_temperature == 0.0 and p.arms["base"].policy.reasoning_temperature == 1.0
    arm = p.arms["etts"]
    assert (arm.env.type, arm.env.suite, arm.env.init) == ("libero", "libero_object", "bundled")
    assert arm.policy.type == "embedded_ecot" and arm.policy.checkpoint.startswith("etts:weights/")
    s = arm.strategy
    assert (s.interval, s.reasoning_samples, s.action_samples, s.history) == (5, 4, 4, 2)
    assert p.arms["best_of_n"].strategy.samples == s.reasoning_samples * s.action_samples


def _trained_goal_bases() -> set[str]:
    """The LIBERO-Goal tasks the shipped policy was trained on: the canonical instructions the
    shipped plan-grounding model knows (one per demonstrated plan)."""
    from etts.models.plan_grounding import PlanGrounding
    from etts.weights import resolve

    return {i.replace(" ", "_") for i in PlanGrounding.load(resolve("etts:weights/libero_goal/plan_grounding")).instructions}


def test_default_is_the_libero_goal_rewrite_run_on_eval_rewrites_only():
    from etts.envs.libero.plus_tasks import rewrites

    p = load_plan("default")
    g = "_grounded_zero_shot"
    assert list(p.arms) == ["base", "base_greedy", f"base{g}", f"best_of_n{g}", f"robomonkey{g}", f"etts{g}"]
    assert p.baseline == f"base{g}" and p.reference == f"etts{g}"
    assert p.arms["base_greedy"].policy.reasoning_temperature == 0.0 and p.arms["base"].policy.reasoning_temperature == 1.0
    arm = p.arms[f"etts{g}"]
    assert (arm.env.type, arm.env.suite, arm.env.category, arm.env.init) == ("libero_plus", "libero_goal", "language", "bundled")
    assert (p.base.first_episode, p.base.episodes) == (0, 1)  # init state 0, as LIBERO-Plus evaluates
    # every arm but the plain base reads the grounded policy, and every judge is the zero-shot one
    zero_shot = "etts:weights/libero_goal/plan_zero_shot"
    for name, a in p.arms.items():
        policy = a.policy.base if name.endswith(g) else a.policy
        assert (a.policy.type == "instruction_grounded") == name.endswith(g), name
        assert policy.checkpoint == "etts:weights/libero_goal/policy" and policy.feedback_steering == "constrain", name
        if name.endswith(g):
            assert a.policy.model == zero_shot and a.verifier.model == zero_shot and a.advisor.model == zero_shot, name
    assert (arm.verifier.type, arm.advisor.type, arm.action_verifier.type) == ("plan_grounded", "plan_grounded", "none")
    s = arm.strategy
    assert (s.interval, s.reasoning_samples, s.action_samples, s.epsilon_scope) == (1, 4, 1, "decision")
    # the same sample budget: best-of-N draws M x N pairs, RoboMonkey M x N policy samples, every step
    assert p.arms[f"best_of_n{g}"].strategy.samples == s.reasoning_samples * s.action_samples
    assert p.arms[f"robomonkey{g}"].strategy.initial_samples == s.reasoning_samples * s.action_samples
    assert {a.strategy.interval for a in p.arms.values() if a.strategy.type != "base"} == {1}
    # held out: the first five `eval` rewrites of each trained task, never a `tune` or `train` one
    bases = _trained_goal_bases()
    assert len(bases) == 8
    evals = rewrites("libero_goal", ("eval",), tuple(sorted(bases)))
    first5 = [t.task_name for b in sorted(bases) for t in [u for u in evals if u.base == b][:5]]
    assert sorted(p.base.tasks) == sorted(first5) and len(p.base.tasks) == 39


def test_libero_goal_full_preset_is_every_eval_rewrite_with_the_defaults_arms_and_one_knob_per_row():
    from etts.envs.libero.plus_tasks import rewrites

    full, default = load_plan("libero_goal_plus_full"), load_plan("default")
    assert full.base.tasks == [t.task_name for t in rewrites("libero_goal", ("eval",), tuple(sorted(_trained_goal_bases())))]
    assert len(full.base.tasks) == 119 and set(default.base.tasks) <= set(full.base.tasks)
    for name in default.arms:
        assert _changed(full.arms[name], default.arms[name]) <= {"name", "out", "tasks", "baseline"}, name
    rows = {n: a for n, a in full.arms.items() if n.startswith(("wo_", "with_"))}
    assert len(rows) == 10
    # the composed strategy without its grounding: the headline's judges and strategy over the plain policy
    plain, headline = rows.pop("wo_grounding_zero_shot"), full.arms["etts_grounded_zero_shot"]
    assert _changed(plain, headline) == {"policy"} and plain.policy == headline.policy.base
    for name, arm in rows.items():
        # each row is its method arm with one knob changed: `etts`, or the composed `etts_grounded_zero_shot`
        of = "etts_grounded_zero_shot" if name.endswith("_grounded_zero_shot") else "etts"
        etts = to_dict(full.arms[of].strategy)
        diff = {k: v for k, v in to_dict(arm.strategy).items() if etts.get(k) != v}
        if name.startswith("wo_"):
            assert len(diff) == 1 and _changed(arm, full.arms[of]) == {"strategy"}, name
        else:  # scaling actions again needs the action verifier back
            assert diff.get("action_samples") == 4 and arm.action_verifier.type == "scene_action", name


def test_full_preset_ablation_rows_change_exactly_one_knob_of_etts():
    from pathlib import Path

    import yaml

    from etts.weights import resolve

    p = load_plan("libero_object_full")
    etts = to_dict(p.arms["etts"].strategy)
    rows = {n: a for n, a in p.arms.items() if n.startswith("wo_")}
    assert len(rows) == 6
    for name, arm in rows.items():
        ablation = yaml.safe_load(Path(resolve(f"etts:configs/ablations/{name}.yaml")).read_text())
        (key, value), = ablation["strategy"].items()
        diff = {k: v for k, v in to_dict(arm.strategy).items() if etts.get(k) != v}
        assert diff == {key: value}, name
    paper = p.arms["etts_paper"].strategy
    assert (paper.interval, paper.reasoning_samples, paper.action_samples) == (10, 20, 20)


def test_libero_object_ablations_are_the_full_presets_rows_on_the_default_episodes():
    full, small, default = load_plan("libero_object_full"), load_plan("libero_object_ablations"), load_plan("libero_object_default")
    rows = [n for n in full.arms if n.startswith("wo_")]
    assert list(small.arms) == ["etts", *rows] and small.baseline == "etts"
    for name in small.arms:
        assert to_dict(small.arms[name].strategy) == to_dict(full.arms[name].strategy), name
    assert small.base.episodes == default.base.episodes and small.base.tasks == default.base.tasks
    assert _changed(small.arms["etts"], default.arms["etts"]) <= {"name", "out", "baseline"}


def test_default_tune_runs_the_default_etts_on_init_states_the_default_never_uses():
    tune, default = load_plan("experiments/object_tune"), load_plan("libero_object_default")
    first, last = tune.base.first_episode, tune.base.first_episode + tune.base.episodes
    assert default.base.first_episode + default.base.episodes <= first < last
    assert _changed(tune.arms["etts"], default.arms["etts"]) <= {"name", "out", "baseline", "first_episode"}
    assert tune.arms["etts_eta02"].strategy.threshold == 0.2 and tune.arms["etts_eta06"].strategy.threshold == 0.6


def test_default_oracle_swaps_one_set_of_modules_per_arm_on_the_tuning_states():
    oracle, tune = load_plan("experiments/object_oracle"), load_plan("experiments/object_tune")
    assert oracle.base.first_episode == tune.base.first_episode and oracle.base.episodes == tune.base.episodes
    assert _changed(oracle.arms["etts"], tune.arms["etts"]) <= {"name", "out", "baseline"}
    kinds = {n: (r.verifier.type, r.advisor.type, r.action_verifier.type) for n, r in oracle.arms.items() if n != "base"}
    assert kinds == {
        "etts": ("vlm", "vlm", "reward_model"),
        "oracle_verifier": ("libero_oracle", "vlm", "reward_model"),
        "oracle_verifier_advisor": ("libero_oracle", "libero_oracle", "reward_model"),
        "oracle_action_verifier": ("vlm", "vlm", "libero_oracle"),
        "oracle_action_verifier_m1": ("vlm", "vlm", "libero_oracle"),
        "oracle_all": ("libero_oracle", "libero_oracle", "libero_oracle"),
    }
    assert oracle.arms["oracle_action_verifier_m1"].strategy.reasoning_samples == 1


def test_default_pro_is_the_default_on_libero_pro_object_perturbations():
    pro, default = load_plan("experiments/object_pro"), load_plan("libero_object_default")
    assert {r.env.suite for r in pro.arms.values()} == {"libero_object_object"}
    assert pro.base.first_episode == default.base.first_episode and pro.base.episodes == default.base.episodes
    for arm in ("base", "etts"):  # the default's arms, only the suite changed
        assert _changed(pro.arms[arm], default.arms[arm]) <= {"name", "out", "env"}
        assert _changed(pro.arms[arm].env, default.arms[arm].env) == {"suite"}
    o = pro.arms["oracle_all"]
    assert (o.verifier.type, o.advisor.type, o.action_verifier.type) == ("libero_oracle",) * 3


def test_default_tune_between_differs_from_the_default_etts_only_in_what_acts_between_decisions():
    between, default = load_plan("experiments/object_tune_between"), load_plan("libero_object_default")
    assert default.base.first_episode + default.base.episodes <= between.base.first_episode
    assert between.base.tasks == ["libero_object/2", "libero_object/4", "libero_object/5"]
    for arm in ("base", "etts"):
        assert _changed(between.arms[arm], default.arms[arm]) <= {"name", "out", "first_episode", "episodes", "tasks"}, arm
    reuse = between.arms["etts_reuse"].strategy
    assert _changed(reuse, default.arms["etts"].strategy) == {"between"} and reuse.between == "reuse_reasoning"


def test_default_tune_feedback_pairs_each_steering_mode_with_the_same_modules():
    fb, between = load_plan("experiments/object_tune_feedback"), load_plan("experiments/object_tune_between")
    assert (fb.base.tasks, fb.base.first_episode, fb.base.episodes) == (
        between.base.tasks, between.base.first_episode, between.base.episodes)
    for arm in ("base", "etts"):
        assert _changed(fb.arms[arm], between.arms[arm]) <= {"name", "out"}, arm
    for plain, steered in (("etts", "etts_constrain"), ("oracle_all", "oracle_all_constrain")):
        a, b = fb.arms[plain], fb.arms[steered]
        assert _changed(a, b) == {"policy"} and _changed(a.policy, b.policy) == {"feedback_steering"}
        assert (a.policy.feedback_steering, b.policy.feedback_steering) == ("encode", "constrain")
    o = fb.arms["oracle_all"]
    assert (o.verifier.type, o.advisor.type, o.action_verifier.type) == ("libero_oracle",) * 3


def test_default_tune_temperature_heats_only_the_reasoning_and_verifies_every_step():
    hot, default = load_plan("experiments/object_tune_temperature"), load_plan("libero_object_default")
    assert default.base.first_episode + default.base.episodes <= hot.base.first_episode
    for t in (2, 3):
        base, etts = hot.arms[f"base_t{t}"], hot.arms[f"etts_t{t}"]
        assert base.policy.reasoning_temperature == etts.policy.reasoning_temperature == float(t)
        assert base.policy.action_temperature == etts.policy.action_temperature == 1.0
        assert _changed(etts.strategy, default.arms["etts"].strategy) == {"interval"} and etts.strategy.interval == 1
        assert to_dict(base.strategy) == to_dict(default.arms["base"].strategy)


@pytest.mark.parametrize("eta", [5, -1, 1.01])
def test_threshold_is_a_normalised_score_threshold(tmp_path, eta):
    with pytest.raises(ConfigError, match=rf"strategy\.threshold must be in \[0, 1\], got {eta:g}"):
        plan(tmp_path, BASE + f"strategy: {{type: etts, threshold: {eta}}}\n")
    for ok in (0, 0.4, 1):
        assert next(iter(plan(tmp_path, BASE + f"strategy: {{type: etts, threshold: {ok}}}\n").arms.values())).strategy.threshold == ok


def test_a_key_given_twice_is_an_error_naming_it_and_its_lines(tmp_path):
    with pytest.raises(ConfigError, match=r"c\.yaml: not valid YAML: duplicate key 'episodes' \(first on line 3\)"):
        plan(tmp_path, BASE + "episodes: 2\nstrategy: etts\nepisodes: 3\n")
    with pytest.raises(ConfigError, match=r"duplicate key 'epsilon'"):
        plan(tmp_path, BASE + "strategy:\n  type: etts\n  epsilon: 0.1\n  epsilon: 0.2\n")
    with pytest.raises(ConfigError, match=r"override 'strategy=\{type: etts, epsilon: 0.1, epsilon: 0.2\}': duplicate key"):
        parse_override("strategy={type: etts, epsilon: 0.1, epsilon: 0.2}")


def test_a_missing_include_names_the_file_that_includes_it(tmp_path):
    (tmp_path / "mid.yaml").write_text("include: [tabletop, not_there.yaml]\n")
    top = tmp_path / "top.yaml"
    top.write_text("include: mid.yaml\n")
    with pytest.raises(ConfigError, match=rf"{tmp_path / 'mid.yaml'}: include 'not_there.yaml': config 'not_there.yaml' not found"):
        load_yaml(top)
    arm = tmp_path / "arm.yaml"
    arm.write_text("include: tabletop\narms:\n  - {name: a, include: [strategies/etts_typo]}\n")
    with pytest.raises(ConfigError, match=rf"arm 'a': include 'strategies/etts_typo' \(in {arm}\): config .* not found"):
        load_plan(arm)


# ----------------------------------------------------------------------------- bounded inputs


@pytest.mark.faults
@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_a_float_knob_must_be_finite(tmp_path, value):
    with pytest.raises(ConfigError, match=r"arm 'etts': strategy\.threshold must be a finite number, got (nan|inf|-inf)"):
        plan(tmp_path, BASE, [f"all_arms.strategy.threshold={value}"])
    with pytest.raises(ConfigError, match=r"strategy\.epsilon must be a finite number"):
        plan(tmp_path, BASE + f"strategy: {{type: etts, epsilon: {value}}}\n")
    with pytest.raises(ConfigError, match=r"strategy\.gripper_range\[1\] must be a finite number"):
        plan(tmp_path, BASE + f"strategy: {{type: robomonkey, gripper_range: [0, {value}]}}\n")


@pytest.mark.faults
@pytest.mark.parametrize("seed, message", [
    ("-1", r"seed must be in \[0, 2\^63\), got -1"),
    (str(2**63), r"seed must be an integer in \[-2\^63, 2\^63\), got 9223372036854775808"),
    (str(2**64 + 5), r"seed must be an integer in \[-2\^63, 2\^63\), got 18446744073709551621"),
])
def test_a_seed_must_be_non_negative_and_fit_in_63_bits(tmp_path, seed, message):
    with pytest.raises(ConfigError, match=message):
        plan(tmp_path, BASE, [f"seed={seed}"])
    assert plan(tmp_path, BASE, [f"seed={2**63 - 1}"]).base.seed == 2**63 - 1


@pytest.mark.faults
def test_an_integer_must_fit_in_64_bits(tmp_path):
    with pytest.raises(ConfigError, match=r"episodes must be an integer in \[-2\^63, 2\^63\)"):
        plan(tmp_path, BASE, [f"episodes={10**30}"])


@pytest.mark.faults
@pytest.mark.parametrize("strategy, message", [
    ("{type: etts, reasoning_samples: 1000000}", r"strategy\.reasoning_samples × strategy\.action_samples = "
     r"1000000 × 20 = 20000000 samples per decision, over the cap of 10000"),
    ("{type: best_of_n, samples: 10001}", r"strategy\.samples = 10001 = 10001 samples per decision"),
    ("{type: robomonkey, initial_samples: 2, resamples: 9999}", r"strategy\.initial_samples \+ strategy\.resamples "
     r"= 2 \+ 9999 = 10001 samples per decision"),
])
def test_samples_per_decision_are_capped(tmp_path, strategy, message):
    with pytest.raises(ConfigError, match=message):
        plan(tmp_path, BASE + f"strategy: {strategy}\n")


def test_the_sample_cap_admits_the_largest_bundled_sweep():
    from etts.config import MAX_SAMPLES_PER_DECISION

    arms = load_plan("sweeps/samples").arms.values()
    most = max(a.strategy.reasoning_samples * a.strategy.action_samples for a in arms if a.strategy.type == "etts")
    assert most == MAX_SAMPLES_PER_DECISION


def _alias_bomb(levels: int) -> str:
    lines = ['&a0 ["x", "x", "x", "x", "x", "x", "x", "x", "x"]']
    lines += [f"&a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, levels + 1)]
    return f"[{', '.join(lines)}]"


@pytest.mark.faults
def test_an_alias_bomb_is_refused_before_it_expands(tmp_path):
    import time

    t0 = time.monotonic()
    with pytest.raises(ConfigError, match=r"c\.yaml: not valid YAML: its aliases expand it past \d+ nodes") as e:
        plan(tmp_path, BASE + f"name: {_alias_bomb(9)}\n")  # 9^10 strings once expanded
    with pytest.raises(ConfigError, match=r"override .*: its aliases expand it past"):
        plan(tmp_path, BASE, [f"name={_alias_bomb(9)}"])
    assert time.monotonic() - t0 < 2 and len(str(e.value)) < 300


@pytest.mark.faults
def test_a_wrong_value_is_quoted_short_in_the_error(tmp_path):
    with pytest.raises(ConfigError, match=r"name must be a string, got \[\[") as e:
        plan(tmp_path, BASE + f"name: {_alias_bomb(4)}\n")  # small enough to load: 9^5 strings expanded
    assert len(str(e.value)) < 300
    with pytest.raises(ConfigError, match=r"episodes must be an integer, got 'x{20,}\.\.\.") as e:
        plan(tmp_path, BASE + f"episodes: {'x' * 100_000}\n")
    assert len(str(e.value)) < 300


@pytest.mark.faults
def test_a_recursive_alias_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"an alias refers to a collection that contains it \(line 3, column 7\)"):
        plan(tmp_path, BASE + "name: &a [*a]\n")


@pytest.mark.faults
def test_deep_nesting_is_refused_not_a_recursion_error(tmp_path):
    with pytest.raises(ConfigError, match=r"c\.yaml: not valid YAML: nested more than 64 levels deep \(line 3"):
        plan(tmp_path, BASE + "all_arms: " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ConfigError, match="override .*: nested more than 64 levels deep"):
        plan(tmp_path, BASE, ["all_arms.x=" + "{a: " * 100 + "1" + "}" * 100])
    anchors = "".join(f"a{i}: &a{i} [*a{i - 1}]\n" for i in range(1, 80))
    with pytest.raises(ConfigError, match="aliases nest it more than 64 levels deep"):
        plan(tmp_path, BASE + "all_arms:\n  a0: &a0 [1]\n" + "".join("  " + ln for ln in anchors.splitlines(True)))


@pytest.mark.faults
def test_an_unreadable_config_is_a_message_naming_the_file(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_bytes(BASE.encode() + b'name: "\xff\xfe"\n')
    with pytest.raises(ConfigError, match=r"c\.yaml: not UTF-8 text \(invalid start byte, byte \d+\); save it as UTF-8"):
        load_plan(p)
    p.write_text(BASE + "# " + "x" * 2**20 + "\n")
    with pytest.raises(ConfigError, match=r"c\.yaml: a config file may be at most 1048576 bytes"):
        load_plan(p)


@pytest.mark.faults
@pytest.mark.parametrize("include", ["5", "[tabletop, 5]", "{a: 1}", "['']"])
def test_include_must_name_configs(tmp_path, include):
    with pytest.raises(ConfigError, match=r"c\.yaml: include must be a config name or a list of config names, got"):
        plan(tmp_path, f"include: {include}\n" + BASE)


@pytest.mark.faults
def test_an_include_chain_is_bounded(tmp_path):
    for i in range(40):
        (tmp_path / f"i{i}.yaml").write_text(f"include: i{i + 1}.yaml\n" if i < 39 else BASE)
    with pytest.raises(ConfigError, match="includes nest more than 32 files deep"):
        load_plan(tmp_path / "i0.yaml")
