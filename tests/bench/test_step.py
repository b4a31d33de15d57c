"""`etts bench step`: where a control step's time goes, as JSON."""

from __future__ import annotations

import json

import pytest

from etts.bench.step import main

PARTS = ["env_step", "policy", "reasoning_verifier", "action_verifier", "advisor", "engine", "other"]


def _run(capsys, args):  # type: ignore[no-untyped-def]
    assert main(args) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_the_profile_splits_a_step_into_its_parts(capsys, tmp_path):
    out = _run(capsys, ["tabletop", "--arm", "etts", "--episodes", "2", "--set", "env.max_steps=30",
                        "--out", str(tmp_path / "p.json")])
    assert {"benchmark", "config", "arm", "episodes", "steps", "queries", "successes", "step_ms", "per_step_ms",
            "share", "wall_s"} <= set(out)
    assert out["benchmark"] == "step" and out["arm"] == "etts" and out["episodes"] == 2 and 0 < out["steps"] <= 60
    per = out["per_step_ms"]
    assert all(per[p] >= 0 for p in PARTS) and per["policy"] > 0 and per["reasoning_verifier"] > 0
    assert {"store_encode", "store_write", "ipc"} <= set(per)
    assert set(out["share"]) == set(PARTS) and sum(out["share"].values()) == pytest.approx(1.0, abs=0.01)
    assert json.loads((tmp_path / "p.json").read_text()) == out


def test_a_base_arm_calls_no_verifier_and_bad_input_is_one_line(capsys):
    out = _run(capsys, ["tabletop_table", "--arm", "base", "--episodes", "1", "--set", "env.max_steps=10"])
    assert out["per_step_ms"]["reasoning_verifier"] == 0 and out["per_step_ms"]["action_verifier"] == 0
    assert main(["tabletop", "--arm", "nope"]) == 2
    assert "tabletop: no arm named 'nope' (arms: " in capsys.readouterr().err
    assert main(["tabletop", "--episodes", "0"]) == 2


@pytest.mark.sim
def test_on_libero_the_env_step_splits_into_physics_and_each_cameras_render(capsys):
    out = _run(capsys, ["libero_object_default", "--arm", "base", "--episodes", "1", "--set", "max_steps=4",
                        "--set", "tasks=[libero_object/0]"])
    per = out["per_step_ms"]
    assert out["steps"] == 4 and per["env/physics"] > 0
    assert per["env/render/agentview"] > 0 and per["env/render/wrist"] > 0
    assert per["env/physics"] + per["env/render/agentview"] + per["env/render/wrist"] <= per["env_step"] * 1.01


def test_an_arm_is_profiled_without_the_configs_baseline_beside_it(capsys):
    from etts.spec.plan import load_plan

    assert load_plan("tabletop_table").baseline == "base"
    out = _run(capsys, ["tabletop_table", "--arm", "etts", "--episodes", "1", "--set", "env.max_steps=10"])
    assert out["arm"] == "etts" and out["per_step_ms"]["reasoning_verifier"] > 0
