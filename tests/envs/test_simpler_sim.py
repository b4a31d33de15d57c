"""SimplerEnv env with its stack (`etts setup simpler`): make, reset, step, render, the layout's
episodes, stand-ins, a killed worker, Vulkan that cannot start, and `etts run` with the base and
E-TTS arms on tiny models.

Slow (SimplerEnv makes each task's scene in seconds): `.ci/run` runs them explicitly after the setup,
with ETTS_REQUIRE_SIMPLER=1 so that a missing setup fails instead of skipping.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess

import numpy as np
import pytest

from etts.envs.simpler import SimplerConfig, default_home, read_manifest
from etts.envs.simpler.client import CAMERA, euler_to_axis_angle
from etts.envs.simpler.layout import TASKS
from etts.protocols import Env
from tests.envs.simpler_source import simpler_home
from tests.policies.common import NORM_STATS

pytestmark = [pytest.mark.sim, pytest.mark.slow]

SIZE = 64
INSTRUCTIONS = {  # as ManiSkill2_real2sim's envs state them
    "widowx_spoon_on_towel": "put the spoon on the towel",
    "widowx_carrot_on_plate": "put carrot on plate",
    "widowx_stack_cube": "stack the green block on the yellow block",
    "widowx_put_eggplant_in_basket": "put eggplant into yellow basket",
}
HOLD = np.array([0.0, 0, 0, 0, 0, 0, 1.0])  # Bridge format: no motion, gripper open


@pytest.fixture(scope="module")
def env():
    simpler_home()
    e = SimplerConfig(image_size=SIZE).build()
    yield e
    e.close()


def test_the_four_tasks_as_simplerenv_states_them(env):
    assert isinstance(env, Env)
    specs = {t.name: t for t in env.tasks()}
    assert list(specs) == list(TASKS)
    for name, spec in specs.items():
        assert spec.instruction == INSTRUCTIONS[name]
        assert spec.max_steps == TASKS[name].max_steps and spec.num_episodes == 24
        assert spec.info["scene"] == TASKS[name].scene and spec.info["overlay"] == TASKS[name].overlay
        assert spec.info["renderer"] in ("cpu", "system")


def test_every_stand_in_is_a_missing_file_and_every_missing_file_is_stood_in(env):
    asset_dir = read_manifest(default_home())["asset_dir"]
    for spec in env.tasks():
        task = TASKS[spec.name]
        recorded = {s["asset"]: s for s in spec.info["stand_ins"]}
        for s in recorded.values():
            assert not os.path.exists(s["path"]) and s["path"].startswith(asset_dir)
        assert ("scene:" + task.scene in recorded) == (
            not os.path.exists(f"{asset_dir}/hab2_bench_assets/stages/{task.scene}.glb"))
        assert ("overlay:" + os.path.basename(task.overlay) in recorded) == (
            not os.path.exists(f"{asset_dir}/{task.overlay}"))


def test_reset_renders_the_layout_at_the_policys_size_and_is_reproducible(env):
    a = env.reset("widowx_carrot_on_plate", 3, 7)
    image = a.images[CAMERA]
    assert image.shape == (SIZE, SIZE, 3) and image.dtype == np.uint8 and image.std() > 5
    assert a.state.shape == (9,) and a.state.dtype == np.float32 and np.isfinite(a.state).all()
    assert a.instruction == INSTRUCTIONS["widowx_carrot_on_plate"] and a.step == 0
    assert len(a.privileged["source_obj_pose"]) == 7 and len(a.privileged["target_obj_pose"]) == 7
    b = env.reset("widowx_carrot_on_plate", 3, 7)
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_allclose(a.privileged["source_obj_pose"], b.privileged["source_obj_pose"])
    c = env.reset("widowx_carrot_on_plate", 4, 7)  # another object configuration
    assert not np.allclose(a.privileged["source_obj_pose"][:2], c.privileged["source_obj_pose"][:2])
    with pytest.raises(ValueError, match="out of range"):
        env.reset("widowx_carrot_on_plate", 24, 0)


def test_an_episode_runs_its_full_length_and_reports_success_at_the_last_step(env):
    env.reset("widowx_stack_cube", 0, 0)
    with pytest.raises(ValueError, match="7-D"):
        env.step(np.zeros(6))
    results = [env.step(HOLD) for _ in range(TASKS["widowx_stack_cube"].max_steps)]
    assert [r.done for r in results] == [False] * 59 + [True]
    assert not any(r.success for r in results[:-1])  # `final`: only the last step's success counts
    last = results[-1]
    assert last.observation.step == 60 and last.observation.image.shape == (SIZE, SIZE, 3)
    assert {"success_now", "grasped", "consecutive_grasp", "episode_stats"} <= set(last.info)
    assert last.info["env_action"] == [0.0] * 6 + [1.0]
    assert not last.info["grasped"] and not last.success  # holding still grasps nothing
    with pytest.raises(RuntimeError, match="reset"):
        env.step(HOLD)


def test_the_arm_moves_as_the_action_says(env):
    start = env.reset("widowx_spoon_on_towel", 0, 0).state[:3]
    for _ in range(5):
        r = env.step(np.array([0.0, 0, 0.01, 0, 0, 0, 1.0]))  # up 1 cm a step
    assert r.observation.state[2] - start[2] > 0.02


def test_every_task_resets_and_steps(env):
    for name in TASKS:
        obs = env.reset(name, 23, 0)
        r = env.step(HOLD)
        assert obs.image.shape == r.observation.image.shape == (SIZE, SIZE, 3)
        assert r.observation.instruction == INSTRUCTIONS[name]


def test_bridge_rotations_convert_as_transforms3d_does():
    python = read_manifest(simpler_home())["python"]
    rpy = [*np.random.default_rng(0).uniform(-3, 3, (50, 3)).tolist(), [0, 0, 0], [np.pi, 0, 0]]
    code = ("import json, sys; from transforms3d.euler import euler2axangle; "
            "print(json.dumps([[float(v) * an for v in ax] for ax, an in (euler2axangle(*x) for x in json.load(sys.stdin))]))")
    out = subprocess.run([python, "-c", code], input=json.dumps(rpy), capture_output=True, text=True, check=True)
    np.testing.assert_allclose([euler_to_axis_angle(x) for x in rpy], json.loads(out.stdout), atol=1e-9)


def test_a_killed_worker_is_an_error_and_the_next_reset_starts_another():
    simpler_home()
    env = SimplerConfig(image_size=SIZE, max_envs=1).build()
    try:
        env.reset("widowx_carrot_on_plate", 0, 0)
        os.kill(env._worker.proc.pid, signal.SIGKILL)
        with pytest.raises(RuntimeError, match=r"exited \(code -9\) during step"):
            env.step(HOLD)
        assert env.reset("widowx_carrot_on_plate", 0, 0).image.shape == (SIZE, SIZE, 3)
    finally:
        env.close()


def _run(tmp_path, capsys, yaml_text: str) -> tuple[int, str]:
    from etts.cli import main

    cfg = tmp_path / "run.yaml"
    cfg.write_text(yaml_text)
    code = main(["run", str(cfg), "--no-progress"])
    return code, capsys.readouterr().err


def test_vulkan_that_cannot_start_is_one_line_naming_the_fix_and_exit_2(tmp_path, capsys, monkeypatch):
    """Without the layer, SAPIEN 2.2.2 on lavapipe cannot make its device (the failure the setup fixes);
    on a GPU machine, a driver file that does not exist."""
    cpu = read_manifest(simpler_home()).get("cpu_vulkan") or {}
    monkeypatch.setenv("VK_ICD_FILENAMES", cpu.get("icd") or str(tmp_path / "no_icd.json"))
    monkeypatch.delenv("VK_INSTANCE_LAYERS", raising=False)
    if cpu.get("lib_dir"):
        monkeypatch.setenv("LD_LIBRARY_PATH", cpu["lib_dir"])
    code, err = _run(tmp_path, capsys, f"name: v\nenv: {{type: simpler, vulkan: system}}\nout: {tmp_path / 'out'}\n"
                                       "policy: {type: tabletop_scripted}\nstrategy: {type: base}\nepisodes: 1\n")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1, err
    assert "cannot start Vulkan" in lines[0] and "etts setup simpler" in lines[0] and "Traceback" not in err
    assert not (tmp_path / "out" / "results.sqlite").exists()


@pytest.fixture(scope="module")
def tiny_ecot(tmp_path_factory):
    """A random tiny LLaVA saved as an E-CoT checkpoint with the Bridge statistics (OpenVLA's classes' stand-in)."""
    from etts.reasoning.ecot import ECOT
    from tests.policies import tiny
    from tests.policies.common import NORM_STATS

    tok = tiny.char_tokenizer([ECOT.prompt(i) for i in INSTRUCTIONS.values()])
    model, proc = tiny.tiny_llava(tok)
    return tiny.save(model, proc, tmp_path_factory.mktemp("tiny_ecot"), NORM_STATS)


def test_etts_run_base_and_etts_arms_on_tiny_models_over_the_four_tasks(tmp_path, capsys, tiny_ecot):
    out = tmp_path / "out"
    code, err = _run(tmp_path, capsys, f"""
name: simpler_tiny
out: {out}
env: {{type: simpler, image_size: {SIZE}}}
policy: {{type: ecot, checkpoint: {tiny_ecot}, device: cpu, dtype: float32, trust_remote_code: false,
          image_placeholder: "<image>", max_reasoning_tokens: 6}}
verifier: {{type: vlm, backend: {{type: transformers, model: "tiny:32", device: cpu}}, prompt: textual,
            camera: {CAMERA}, history_images: false}}
action_verifier: {{type: fixed, scores: [0.1, 0.9, 0.4]}}
advisor: {{type: vlm, backend: {{type: transformers, model: "tiny:32", device: cpu}}, max_new_tokens: 4}}
strategy: {{type: etts, interval: 2, reasoning_samples: 2, action_samples: 2, history: 1, epsilon: 0.0,
            threshold: 0.99, normalizer: minmax}}
episodes: 1
max_steps: 3
baseline: base
arms:
  - {{name: base, set: {{strategy: {{type: base}}}}}}
  - {{name: etts}}
""")
    assert code == 0, err
    con = sqlite3.connect(out / "results.sqlite")
    rows = con.execute("SELECT arm, task, status, steps, info FROM episodes").fetchall()
    assert sorted((a, t) for a, t, *_ in rows) == sorted((a, t) for a in ("base", "etts") for t in TASKS)
    assert {s for _, _, s, _, _ in rows} == {"ok"} and {n for *_, n, _ in rows} == {3}
    for _, task, _, _, info in rows:
        info = json.loads(info)
        assert info["simpler_env"] == TASKS[task].env_id and isinstance(info["stand_ins"], list)
        assert isinstance(info["partial_success"], bool) and "is_src_obj_grasped" in info["simpler_episode_stats"]


def test_the_scripted_expert_solves_episode_0_of_every_task_through_etts_run(tmp_path, capsys):
    from etts.cli import main

    out = tmp_path / "expert"
    code = main(["run", "simpler_widowx_expert", "--set", "episodes=1", "--out", str(out), "--no-progress"])
    assert code == 0, capsys.readouterr().err
    rows = sqlite3.connect(out / "results.sqlite").execute("SELECT task, success, steps, info FROM episodes").fetchall()
    assert sorted(t for t, *_ in rows) == sorted(TASKS)
    for task, success, steps, info in rows:
        assert success == 1 and steps == TASKS[task].max_steps, task  # success at the last step
        assert json.loads(info)["partial_success"] is True


@pytest.fixture(scope="module")
def tiny_reward_model(tmp_path_factory):
    """A random tiny Qwen2.5-VL reward model over Bridge-format actions (the preset's verifier class)."""
    from etts.verifiers.reward_net import RewardNet

    stats = NORM_STATS["bridge_orig"]["action"]
    return RewardNet.create("tiny:32", stats["q01"], stats["q99"]).save(tmp_path_factory.mktemp("tiny_rm"))


def test_the_paper_preset_runs_its_four_arms_at_the_papers_budgets_on_tiny_models(tmp_path, capsys, tiny_ecot,
                                                                                   tiny_reward_model):
    """simpler_widowx with only its models' locations replaced by tiny random models of the same
    classes (and the trace length cut): one decision step (t = 10) per arm at the paper's budgets."""
    from etts.cli import main

    out = tmp_path / "paper"
    sets = [
        f"policy.checkpoint={tiny_ecot}", "policy.device=cpu", "policy.dtype=float32",
        "policy.trust_remote_code=false", "policy.image_placeholder=<image>", "policy.max_reasoning_tokens=4",
        "verifier.backend.model=tiny:32", "verifier.backend.device=cpu",
        "advisor.backend.model=tiny:32", "advisor.backend.device=cpu", "advisor.max_new_tokens=4",
        f"action_verifier.path={tiny_reward_model}", "action_verifier.device=cpu",
        "tasks=[widowx_carrot_on_plate]", "episodes=1", "max_steps=11", f"env.image_size={SIZE}",
    ]
    code = main(["run", "gpu/simpler_widowx", "--out", str(out), "--no-progress", *[a for s in sets for a in ("--set", s)]])
    assert code == 0, capsys.readouterr().err
    con = sqlite3.connect(out / "results.sqlite")
    rows = con.execute("SELECT arm, status, steps, calls FROM episodes").fetchall()
    assert sorted(r[0] for r in rows) == ["base", "best_of_n", "etts", "robomonkey"]
    assert {r[1] for r in rows} == {"ok"} and {r[2] for r in rows} == {11}
    calls = {arm: json.loads(c) for arm, _, _, c in rows}
    # one decision (t = 10) after ten single-sample steps: E-TTS's batches B <= M = 20 of N = 20 actions each
    batches = calls["etts"]["reasoning_samples"] - 10
    assert 1 <= batches <= 20 and calls["etts"]["action_samples"] == 10 + 20 * batches
    assert calls["best_of_n"]["reasoning_samples"] == 10 + 15  # N = 15 pairs
    assert calls["robomonkey"]["action_verifier_items"] == 10  # K = 10 resampled actions scored
    stats = NORM_STATS["bridge_orig"]["action"]
    for _, record in con.execute("SELECT arm, record FROM decisions WHERE is_decision = 1"):
        rec = json.loads(record)
        action = np.asarray(rec["candidates"][rec["executed"]]["action"], dtype=float)
        # un-normalised onto the Bridge statistics' [q01, q99]; the gripper (mask false) is its bin's raw value
        assert (action[:6] >= np.asarray(stats["q01"][:6]) - 1e-6).all()
        assert (action[:6] <= np.asarray(stats["q99"][:6]) + 1e-6).all()
        assert -1.0 <= action[6] <= 1.0
