"""`etts config --explain`: every knob with its type, range, default, value and doc."""

from __future__ import annotations

import dataclasses

import pytest

from etts.cli import main
from etts.engine.strategies import EttsConfig
from etts.explain import attribute_docs, explain, knob_rows, value_range


def _table(text: str, section: str) -> dict[str, list[str]]:
    """knob -> [type, range, default, value, doc] of one `## section` table."""
    block = text.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in block.splitlines()[3:]:
        if line.startswith("| "):
            cells = [c.strip().replace("\\|", "|") for c in line.strip("|").split(" | ")]
            rows[cells[0]] = cells[1:]
    return rows


def test_explain_strategies_etts_prints_every_knob_with_range_default_and_doc(capsys):
    assert main(["config", "--explain", "strategies/etts"]) == 0
    rows = _table(capsys.readouterr().out, "strategy")
    knobs = {f"strategy.{f.name}" for f in dataclasses.fields(EttsConfig) if f.init}
    assert knobs | {"strategy.type"} == set(rows)
    assert rows["strategy.epsilon"] == ["float", "[0.0, 1.0]", "0.1", "0.1", "ε: exploration probability"]
    assert rows["strategy.reasoning_samples"][:4] == ["int", "≥ 1", "20", "20"]
    assert rows["strategy.normalizer"][1] == "sigmoid | softmax | minmax | rank | calibrated"
    assert rows["strategy.type"][3] == "etts" and "robomonkey" in rows["strategy.type"][1]
    # a knob without knob(doc=...) gets its doc from the class docstring's Attributes section
    assert rows["strategy.feedback"][4].startswith("generate feedback for rejected batches")


def test_explain_a_full_config_shows_the_resolved_values_of_one_arm():
    text = explain("libero_object_default", "etts")
    assert text.startswith("# libero_object_default: arm etts")
    for section in ("run", "env", "policy", "verifier", "action_verifier", "advisor", "strategy"):
        assert f"## {section}\n" in text
    strategy = _table(text, "strategy")
    assert strategy["strategy.reasoning_samples"][2:4] == ["20", "4"]  # class default, then the embedded budget
    assert _table(text, "run")["episodes"][3] == "2"
    assert _table(text, "verifier")["verifier.backend.model"][3] == "etts:weights/reasoning_verifier"
    assert "base" in _table(explain("libero_object_default", "base"), "strategy")["strategy.type"][3]


def test_explain_every_bundled_config_resolves():
    from etts.presets import grouped

    for items in grouped().values():
        for name, _ in items:
            assert explain(name).startswith(f"# {name}")


def test_explain_errors_name_the_config_or_arm(capsys):
    assert main(["config", "--explain", "strategies/etss"]) == 2
    assert "did you mean 'strategies/etts'" in capsys.readouterr().err
    assert main(["config", "default", "--explain", "--arms", "base,etts"]) == 2
    assert "one arm" in capsys.readouterr().err
    assert main(["config", "default", "--explain", "--arms", "etss"]) == 2
    assert "no arm named 'etss' in default (arms: base, base_greedy" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("meta", "text"),
    [({"ge": 0, "le": 1}, "[0, 1]"), ({"gt": 0.0, "le": 1.0}, "(0.0, 1.0]"), ({"ge": 1}, "≥ 1"), ({"lt": 5}, "< 5"), ({}, "")],
)
def test_value_range_formats_the_knob_bounds(meta, text):
    assert value_range(int, meta) == text


def test_attribute_docs_join_continuation_lines():
    docs = attribute_docs(EttsConfig)
    assert docs["joint_scoring"].endswith("then Ŝ_a.") and "  " not in docs["joint_scoring"]
    assert [r[0] for r in knob_rows(EttsConfig())][:2] == ["type", "interval"]


def test_explain_says_which_modules_read_the_history():
    from etts.explain import explain

    reads = explain("tabletop_buttons", arm="etts")
    assert "K = 3 (`strategy.history`): the reasoning verifier (buttons_oracle) reads it; the advisor (buttons_oracle) reads it." in reads
    blind = explain("tabletop", arm="etts")
    assert "(tabletop_oracle) reads no history" in blind and "K has no effect on this arm." in blind
    assert "K has no effect" not in explain("tabletop_buttons", arm="wo_history")


def test_summary_says_what_each_arm_of_the_default_runs(capsys):
    from etts.explain import summary
    from etts.spec.plan import load_plan

    plan = load_plan("default")
    head = summary(plan.arms["etts_grounded_zero_shot"], "etts_grounded_zero_shot")
    for part in ("`instruction_grounded` (`etts:weights/libero_goal/plan_zero_shot`) over `embedded_ecot`",
                 "Δ = 1 control step", "M = 4 reasoning batches of N = 1 action each", "η = 0.4", "ε = 0.1 drawn per decision",
                 "reasoning verifier `plan_grounded` (`etts:weights/libero_goal/plan_zero_shot`) over `scene_consistency`",
                 "action verifier none", "history: K = 2, read by no module"):
        assert part in head, part
    assert summary(plan.arms["base"], "base").endswith("one sample per control step, nothing verified.")
    assert "strategy `robomonkey`" in summary(plan.arms["robomonkey_grounded_zero_shot"])
    # an arm whose verifier reads H_t says so; one with feedback off says that
    buttons = load_plan("tabletop_buttons").arms
    assert any("read by the verifier" in summary(c) for c in buttons.values())
    reader = next(c for c in buttons.values() if "read by the verifier" in summary(c))
    no_window = reader.__class__(**{**reader.__dict__, "strategy": dataclasses.replace(reader.strategy, history=0)})
    assert "history: K = 0, so none is passed (the verifier" in summary(no_window)
    assert "no feedback" in summary(plan.arms["etts_grounded_zero_shot"].__class__(
        **{**plan.arms["etts_grounded_zero_shot"].__dict__,
           "strategy": dataclasses.replace(plan.arms["etts_grounded_zero_shot"].strategy, feedback=False)}))
    assert main(["config", "default", "--summary"]) == 0
    out = capsys.readouterr().out
    assert out.count("Arm `") == len(plan.arms) and head in out
