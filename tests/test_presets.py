"""`etts list configs`: product presets first, experiment presets only under their group."""

from __future__ import annotations

from etts.cli import main
from etts.presets import format_list, grouped
from etts.spec.plan import load_plan


def test_experiment_presets_are_listed_only_under_their_group(capsys):
    assert main(["list", "configs"]) == 0
    text = capsys.readouterr().out
    product, _, rest = text.partition("\nstrategies/")
    assert product.startswith("presets:") and "  default " in product and "  libero_object_full " in product
    assert "experiments/" not in product and "object_tune" not in product and "object_oracle" not in product
    experiments = text.split("\nexperiments/:", 1)[1]
    for name in ("object_oracle", "object_pro", "object_tune", "object_tune_between", "object_tune_feedback",
                 "object_tune_temperature"):
        assert f"  experiments/{name} " in experiments
    assert text == format_list() + "\n"


def test_every_group_is_a_folder_and_experiments_run_by_their_group_name():
    groups = grouped()
    assert list(groups)[:7] == ["", "components", "strategies", "ablations", "policies", "sweeps", "experiments"]
    assert all("/" not in name for name, _ in groups[""])
    plan = load_plan("experiments/object_tune")
    assert plan.base.name == "object_tune" and plan.base.first_episode == 40


def test_summary_line_is_the_first_sentence_of_the_leading_comment(tmp_path):
    from etts.presets import summary_line

    cfg = tmp_path / "c.yaml"
    cfg.write_text("# Hotter reasoning: the base policy at\n# temperature 3. More detail here.\nname: x\n# not this\n")
    assert summary_line(cfg) == "Hotter reasoning: the base policy at temperature 3."
    assert summary_line(cfg, width=20) == "Hotter reasoning: t…"
    cfg.write_text("name: x\n")
    assert summary_line(cfg) == ""


def test_every_bundled_run_config_parses():
    from pathlib import Path

    import etts
    from etts.spec.plan import load_plan

    root = Path(etts.__file__).parent / "configs"
    names = [str(p.relative_to(root))[:-5] for p in [*root.glob("*.yaml"), *root.glob("experiments/*.yaml")]]
    assert "experiments/goal_plus_steer_gate" in names
    for name in names:
        assert load_plan(name).arms, name


def test_the_rewrite_gates_steer_the_plan_by_feedback_at_every_step():
    from etts.spec.plan import load_plan

    steer = load_plan("experiments/goal_plus_steer_gate").arms
    for name in ("oracle_steer_d1", "oracle_steer_va_d1", "oracle_steer"):
        arm = steer[name]
        assert arm.policy.feedback_steering == "constrain" and arm.strategy.epsilon_scope == "decision", name
        assert arm.advisor.type == "libero_oracle" and arm.advisor.plan, name
        assert len(arm.tasks) == 60 and arm.env.category == "language"
    assert steer["oracle_steer_d1"].strategy.interval == 1 and steer["oracle_steer"].strategy.between == "reuse_reasoning"
    assert steer["oracle_steer_va_d1"].action_verifier.type == "none"
    trained = load_plan("experiments/goal_plus_trained_gate").arms["etts_d1"]
    assert (trained.verifier.type, trained.advisor.type, trained.action_verifier.type) == ("vlm", "vlm", "reward_model")
    assert trained.policy.feedback_steering == "constrain" and trained.strategy.interval == 1


def test_components_have_no_arms_and_are_listed_apart_from_the_presets():
    from etts.config import load_yaml

    groups = grouped()
    assert {n for n, _ in groups["components"]} == {"components/libero_object", "components/libero_goal_plus"}
    assert all(not load_yaml(path).get("arms") for _, path in groups["components"])
    assert all(load_yaml(path).get("arms") or name == "tabletop" for name, path in groups[""])  # tabletop: one arm, etts


def _files_read(name: str, monkeypatch) -> set[str]:
    import etts.config as config

    seen: set[str] = set()
    read = config._read_config

    def spy(path):
        seen.add(str(path.relative_to(config.BUNDLED_DIR).with_suffix("")))
        return read(path)

    monkeypatch.setattr(config, "_read_config", spy)
    load_plan(name)
    return seen


def test_the_default_does_not_resolve_through_its_negative_control(monkeypatch):
    for name in ("default", "libero_goal_plus_full"):
        read = _files_read(name, monkeypatch)
        assert "components/libero_goal_plus" in read and "components/libero_object" not in read, name
        assert not any(f.startswith("libero_object") for f in read), name


#: each arm's store binding (`etts.eval.store.episode_config.config_hash`): a store written before a preset's files
#: were reorganised must stay resumable, so moving a block between files may not change these
BINDINGS = {
    "default": {"base": "baa5494ceeb7a2f1", "base_greedy": "6797b78c90ed1b16", "base_grounded_zero_shot": "ab34f1e7a92e9174",
                "best_of_n_grounded_zero_shot": "0680121149fc3fef", "robomonkey_grounded_zero_shot": "4d9f30b63a81a27c",
                "etts_grounded_zero_shot": "8949bb432a25dfe4"},
    "libero_goal_plus_full": {
        "base": "baa5494ceeb7a2f1", "base_greedy": "6797b78c90ed1b16", "best_of_n": "a8a5ca384a02b693",
        "robomonkey": "6e675809c50dccfd", "etts": "6fef129bf6bc6ab3", "base_grounded": "eb9bf3888f37d159",
        "best_of_n_grounded": "220735ae29828cb7", "robomonkey_grounded": "dca6f67bf45332c2",
        "etts_grounded": "ab9119336f7ffb4d", "base_grounded_zero_shot": "ab34f1e7a92e9174",
        "etts_grounded_zero_shot": "8949bb432a25dfe4",
        "best_of_n_grounded_zero_shot": "0680121149fc3fef", "robomonkey_grounded_zero_shot": "4d9f30b63a81a27c", "wo_feedback": "7dfb00050d739374",
        "wo_reasoning_scaling": "a947981a74b380f7", "wo_epsilon_greedy": "279175c03608ebf6",
        "wo_history": "9c8858ea8405ba88", "with_action_scaling": "bb8f16b257cf5c0f",
        "with_action_scaling_wo_joint_scoring": "60084ee743e49611"},
    "libero_object_default": {"base": "659cdbd86a11b5c7", "base_greedy": "c73d23deb6a8fbad", "best_of_n": "b4ab3baa1c962aaf",
                              "etts": "243c53503cac22e5", "robomonkey": "46687ed4222dd1bd"},
}


def test_the_presets_store_bindings_are_those_their_stores_were_written_with():
    from etts.config import to_dict
    from etts.eval.store.episode_config import config_hash

    for name, want in BINDINGS.items():
        arms = load_plan(name).arms
        assert {a: config_hash(to_dict(arms[a])) for a in want} == want, name
