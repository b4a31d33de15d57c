"""`etts list configs`: product presets first, experiment presets only under their group."""

from __future__ import annotations

from etts.cli import main
from etts.eval.spec import load_plan
from etts.presets import format_list, grouped


def test_experiment_presets_are_listed_only_under_their_group(capsys):
    assert main(["list", "configs"]) == 0
    text = capsys.readouterr().out
    product, _, rest = text.partition("\nstrategies/")
    assert product.startswith("presets:") and "  default " in product and "  libero_object_full " in product
    assert "experiments/" not in product and "default_tune" not in product and "default_oracle" not in product
    experiments = text.split("\nexperiments/:", 1)[1]
    for name in ("default_oracle", "default_pro", "default_tune", "default_tune_between", "default_tune_feedback",
                 "default_tune_temperature"):
        assert f"  experiments/{name} " in experiments
    assert text == format_list() + "\n"


def test_every_group_is_a_folder_and_experiments_run_by_their_group_name():
    groups = grouped()
    assert list(groups)[:6] == ["", "strategies", "ablations", "policies", "sweeps", "experiments"]
    assert all("/" not in name for name, _ in groups[""])
    plan = load_plan("experiments/default_tune")
    assert plan.base.name == "default_tune" and plan.base.first_episode == 40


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
    from etts.eval.spec import load_plan

    root = Path(etts.__file__).parent / "configs"
    names = [str(p.relative_to(root))[:-5] for p in [*root.glob("*.yaml"), *root.glob("experiments/*.yaml")]]
    assert "experiments/goal_plus_steer_gate" in names
    for name in names:
        assert load_plan(name).arms, name


def test_the_rewrite_gates_steer_the_plan_by_feedback_at_every_step():
    from etts.eval.spec import load_plan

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
