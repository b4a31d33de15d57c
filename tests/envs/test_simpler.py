"""SimplerEnv env, our side: the config, the pipe protocol, the worker's start and death, the Vulkan
choice, the stand-ins' files, and the Bridge layout against SimplerEnv's own evaluation scripts.

None of these needs SimplerEnv's stack (tests/envs/test_simpler_sim.py does): the worker is run by
this interpreter, which lacks it, or replaced by small scripts that die or hang as a worker might.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest

from etts.config import ConfigError, parse_component
from etts.envs.base import EnvConfig
from etts.envs.simpler import SimplerConfig, read_manifest, wire
from etts.envs.simpler import vulkan as vk
from etts.envs.simpler.layout import CONTROL_FREQ, SIM_FREQ, TASKS
from etts.envs.simpler.standins import OVERLAY_STANDIN, missing, textured_obj
from etts.registry import ENVS
from tests.envs.simpler_source import simplerenv_source


def test_registered_parsed_and_light():
    cfg = parse_component(EnvConfig, {"type": "simpler", "image_size": 128, "vulkan": "cpu"}, "env")
    assert isinstance(cfg, SimplerConfig) and cfg.image_size == 128 and "simpler" in ENVS.names()
    with pytest.raises(ConfigError, match="env.vulkan"):
        parse_component(EnvConfig, {"type": "simpler", "vulkan": "gpu"}, "env")
    code = ("import sys, etts, etts.envs.simpler; from etts.registry import ENVS; ENVS.names(); "
            "print([m for m in ('sapien', 'simpler_env', 'mani_skill2_real2sim', 'gymnasium', 'etts.envs.simpler.client') "
            "if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


# ----------------------------------------------------------------------------- the pipe protocol


def test_wire_round_trips_arrays_scalars_and_nesting():
    msg = {"image": np.arange(24, dtype=np.uint8).reshape(2, 4, 3), "state": np.float32([1.5, -2]),
           "n": np.int64(3), "flag": np.bool_(True), "nested": [{"q": np.zeros((0, 7))}, ("a", 1)]}
    r, w = os.pipe()
    try:
        wire.send(w, msg)
        out = wire.recv(r, timeout=5)
    finally:
        os.close(r), os.close(w)
    assert out["image"].dtype == np.uint8 and out["image"].shape == (2, 4, 3)
    np.testing.assert_array_equal(out["image"], msg["image"])
    assert out["state"].dtype == np.float32 and out["n"] == 3 and out["flag"] is True
    assert out["nested"][0]["q"].shape == (0, 7) and out["nested"][1] == ("a", 1)
    out["image"][0, 0, 0] = 9  # a decoded array is the receiver's own, writable


def test_wire_never_pickles_numpy_objects():
    """A numpy-2 pickle of an array does not load under numpy 1: only plain values go over."""
    import pickle

    r, w = os.pipe()
    try:
        wire.send(w, {"a": np.ones(3)})
        raw = os.read(r, 1 << 16)[4:]
    finally:
        os.close(r), os.close(w)
    assert b"numpy" not in raw
    assert isinstance(pickle.loads(raw)["a"], dict)


def test_wire_deadline_closed_pipe_and_corrupt_length():
    r, w = os.pipe()
    try:
        os.write(w, b"\x00\x00")  # half a header, then nothing
        with pytest.raises(wire.WireTimeout):
            wire.recv(r, timeout=0.2)
    finally:
        os.close(r), os.close(w)
    r, w = os.pipe()
    os.close(w)
    with pytest.raises(wire.WireClosed):
        wire.recv(r, timeout=1)
    os.close(r)
    r, w = os.pipe()
    try:
        os.write(w, b"\xff\xff\xff\xff")
        with pytest.raises(ValueError, match="limit"):
            wire.recv(r, timeout=1)
    finally:
        os.close(r), os.close(w)


def test_wire_message_larger_than_the_pipe_buffer():
    big = {"image": np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)}
    r, w = os.pipe()
    t = threading.Thread(target=wire.send, args=(w, big))
    t.start()
    try:
        out = wire.recv(r, timeout=10)
    finally:
        t.join()
        os.close(r), os.close(w)
    np.testing.assert_array_equal(out["image"], big["image"])


# ----------------------------------------------------------------------------- starting the worker


def _fake_python(tmp_path: Path, body: str) -> str:
    path = tmp_path / "python"
    path.write_text("#!/bin/sh\n" + textwrap.dedent(body))
    path.chmod(0o755)
    return str(path)


def test_no_setup_names_the_setup_command(tmp_path):
    cfg = SimplerConfig(home=str(tmp_path / "none"))
    with pytest.raises(RuntimeError, match="etts setup simpler"):
        cfg.build()
    cfg = SimplerConfig(python=str(tmp_path / "missing" / "python"), vulkan="system")
    with pytest.raises(RuntimeError, match=r"does not exist: run `etts setup simpler`"):
        cfg.build()


def test_an_interpreter_without_the_stack_is_one_line_naming_the_setup(tmp_path):
    """The real worker, run by this interpreter (numpy 2, no SAPIEN): it reports what is missing."""
    cfg = SimplerConfig(python=sys.executable, home=str(tmp_path), vulkan="system")
    with pytest.raises(RuntimeError) as e:
        cfg.build()
    msg = str(e.value)
    assert "\n" not in msg and "SimplerEnv is not installed in" in msg and "etts setup simpler" in msg


def test_a_worker_that_dies_at_start_is_named_with_its_last_words(tmp_path):
    python = _fake_python(tmp_path, "echo 'fatal: no display' >&2\nexit 3\n")
    with pytest.raises(RuntimeError) as e:
        SimplerConfig(python=python, home=str(tmp_path), vulkan="system").build()
    msg = str(e.value)
    assert "exited (code 3)" in msg and "fatal: no display" in msg and "\n" not in msg


def test_a_worker_that_hangs_at_start_meets_its_deadline(tmp_path):
    python = _fake_python(tmp_path, "exec sleep 60\n")
    with pytest.raises(RuntimeError, match=r"no reply to start within 0.5 s"):
        SimplerConfig(python=python, home=str(tmp_path), vulkan="system", start_timeout_s=0.5).build()


def _scripted_worker(tmp_path: Path, replies: str) -> str:
    """A fake interpreter running a Python script that answers the first request(s) as told."""
    script = tmp_path / "fake_worker.py"
    script.write_text(textwrap.dedent(f"""
        import os, sys, time
        sys.path.insert(0, {str(Path(wire.__file__).parent)!r})
        import wire
        out = sys.stdout.fileno()
        wire.send(out, {{"ok": True, "versions": {{}}, "python": "fake"}})
        {replies}
    """))
    return _fake_python(tmp_path, f'exec {shlex.quote(sys.executable)} {shlex.quote(str(script))}\n')


def test_a_worker_that_dies_mid_request_is_an_error_and_the_next_reset_restarts_it(tmp_path):
    replies = """
        msg = wire.recv(0)
        assert msg["cmd"] == "tasks"
        rows = [{"name": n, "env_id": "X", "instruction": "do " + n, "max_steps": 3, "scene": "s", "robot": "r",
                 "overlay": "o", "stand_ins": []} for n in msg["args"]["names"]]
        wire.send(out, {"ok": True, "value": rows})
        msg = wire.recv(0)
        print("segfault in the renderer", file=sys.stderr, flush=True)
        os._exit(139)
    """
    python = _scripted_worker(tmp_path, replies)
    env = SimplerConfig(python=python, home=str(tmp_path), vulkan="system").build()
    try:
        assert [t.name for t in env.tasks()] == list(TASKS)
        with pytest.raises(RuntimeError) as e:
            env.reset("widowx_carrot_on_plate", 0, 0)
        assert "exited (code 139) during reset" in str(e.value) and "segfault in the renderer" in str(e.value)
        first = env._worker
        with pytest.raises(RuntimeError, match="during reset"):  # a fresh worker (which dies the same way)
            env.reset("widowx_carrot_on_plate", 0, 0)
        assert env._worker is not first
    finally:
        env.close()


def test_a_worker_that_stops_answering_is_stopped_at_the_deadline(tmp_path):
    replies = """
        wire.recv(0)
        print("stuck in vkQueueSubmit", file=sys.stderr, flush=True)
        time.sleep(60)
    """
    python = _scripted_worker(tmp_path, replies)
    env = SimplerConfig(python=python, home=str(tmp_path), vulkan="system", start_timeout_s=1.0).build()
    try:
        with pytest.raises(RuntimeError, match=r"no reply to tasks within 1 s; stopped it \(last stderr: stuck in vkQueueSubmit\)"):
            env.tasks()
        assert not env._worker.alive()
    finally:
        env.close()


def test_a_failed_request_carries_the_workers_message(tmp_path):
    replies = """
        wire.recv(0)
        wire.send(out, {"ok": False, "kind": "error", "message": "KeyError: 'widowx_x'", "traceback": "Traceback..."})
        wire.recv(0)
    """
    python = _scripted_worker(tmp_path, replies)
    env = SimplerConfig(python=python, home=str(tmp_path), vulkan="system").build()
    try:
        with pytest.raises(RuntimeError, match=r"SimplerEnv tasks failed: KeyError: 'widowx_x'"):
            env.tasks()
    finally:
        env.close()


# ----------------------------------------------------------------------------- Vulkan


def _cpu_manifest(tmp_path: Path) -> dict:
    icd = tmp_path / "lvp_icd.json"
    icd.write_text("{}")
    (tmp_path / "layer").mkdir()
    return {"cpu_vulkan": {"icd": str(icd), "lib_dir": str(tmp_path / "lib"), "layer_dir": str(tmp_path / "layer")}}


def test_cpu_rendering_sets_the_driver_layer_and_library_path_for_the_worker_only(tmp_path):
    manifest = _cpu_manifest(tmp_path)
    base = {"PATH": "/bin", "VK_INSTANCE_LAYERS": "VK_LAYER_KHRONOS_validation"}
    env, kind = vk.worker_env("auto", manifest, base=base, gpu=False)
    assert kind == "cpu"
    assert env["VK_ICD_FILENAMES"] == manifest["cpu_vulkan"]["icd"]
    assert env["VK_LAYER_PATH"].split(os.pathsep)[0] == manifest["cpu_vulkan"]["layer_dir"]
    assert env["VK_INSTANCE_LAYERS"].split(os.pathsep) == [vk.LAYER_NAME, "VK_LAYER_KHRONOS_validation"]
    assert env["LD_LIBRARY_PATH"] == manifest["cpu_vulkan"]["lib_dir"]
    assert "VK_ICD_FILENAMES" not in os.environ or os.environ["VK_ICD_FILENAMES"] != env["VK_ICD_FILENAMES"]


def test_a_gpu_driver_or_a_chosen_icd_leaves_vulkan_as_it_is(tmp_path):
    manifest = _cpu_manifest(tmp_path)
    env, kind = vk.worker_env("auto", manifest, base={"PATH": "/bin"}, gpu=True)
    assert kind == "system" and env == {"PATH": "/bin"}
    env, kind = vk.worker_env("auto", {}, base={"VK_ICD_FILENAMES": "/x.json"}, gpu=False)
    assert kind == "system" and env == {"VK_ICD_FILENAMES": "/x.json"}
    assert vk.worker_env("system", {}, base={}, gpu=False) == ({}, "system")


def test_cpu_rendering_without_a_setup_names_the_fix(tmp_path):
    with pytest.raises(RuntimeError, match="no GPU Vulkan driver here and no CPU renderer set up: run `etts setup simpler`"):
        vk.worker_env("auto", {}, base={}, gpu=False)
    with pytest.raises(RuntimeError, match="etts setup simpler"):
        vk.worker_env("cpu", {"cpu_vulkan": {"icd": str(tmp_path / "gone.json"), "layer_dir": str(tmp_path)}}, base={})


def test_gpu_detection_needs_a_driver_and_a_device(tmp_path):
    icd, dev = tmp_path / "icd.d", tmp_path / "dev"
    icd.mkdir(), dev.mkdir()
    (icd / "lvp_icd.x86_64.json").write_text("{}")
    assert not vk.gpu_vulkan_present((str(icd),), str(dev))
    (icd / "nvidia_icd.json").write_text("{}")
    assert not vk.gpu_vulkan_present((str(icd),), str(dev))  # a driver but no GPU
    (dev / "nvidia0").write_text("")
    assert vk.gpu_vulkan_present((str(icd),), str(dev))


def test_etts_run_without_simplerenv_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ETTS_SIMPLER_HOME", str(tmp_path / "nothing"))
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"name: s\nenv: {{type: simpler}}\npolicy: {{type: tabletop_scripted}}\nout: {tmp_path / 'out'}\n"
                   "strategy: {type: base}\nepisodes: 1\n")
    from etts.cli import main

    code = main(["run", str(cfg), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines == [lines[0]] and "etts setup simpler" in lines[0] and "Traceback" not in err


# ----------------------------------------------------------------------------- stand-ins


def _assets(tmp_path: Path, *, table: bool, photo: bool, eggplant: bool) -> Path:
    root = tmp_path / "data"
    (root / "hab2_bench_assets" / "stages").mkdir(parents=True)
    (root / "real_inpainting").mkdir()
    model = root / "custom" / "models" / "eggplant"
    model.mkdir(parents=True)
    (model / "collision.obj").write_text("o eggplant\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    (model / "eggplanttexture.png").write_bytes(b"png")
    if table:
        (root / "hab2_bench_assets" / "stages" / "bridge_table_1_v2.glb").write_bytes(b"glb")
    if photo:
        (root / "real_inpainting" / "bridge_sink.png").write_bytes(b"png")
    if eggplant:
        (model / "textured.dae").write_text("<dae/>")
    return root


def test_stand_ins_are_listed_only_for_missing_files(tmp_path):
    root = _assets(tmp_path / "a", table=False, photo=False, eggplant=False)
    found = missing(root, "bridge_table_1_v2", "real_inpainting/bridge_sink.png", ["eggplant"])
    assert [m["asset"] for m in found] == ["overlay:bridge_sink.png", "scene:bridge_table_1_v2", "visual:eggplant"]
    assert next(m for m in found if m["asset"].startswith("overlay"))["stand_in"] == OVERLAY_STANDIN
    assert "0.87 m" in next(m for m in found if m["asset"].startswith("scene"))["stand_in"]
    full = _assets(tmp_path / "b", table=True, photo=True, eggplant=True)
    assert missing(full, "bridge_table_1_v2", "real_inpainting/bridge_sink.png", ["eggplant"]) == []


def test_the_eggplant_stand_in_is_its_collision_mesh_in_its_texture(tmp_path):
    root = _assets(tmp_path, table=True, photo=True, eggplant=False)
    obj, texture = textured_obj(root / "custom" / "models" / "eggplant", tmp_path / "cache")
    text = obj.read_text().splitlines()
    assert texture == "eggplanttexture.png" and text[0] == "mtllib standin.mtl"
    assert text.index("usemtl standin") < text.index("f 1/1 2/2 3/3") and "vt 0 1" in text
    mtl = (obj.parent / "standin.mtl").read_text()
    assert f"map_Kd {(root / 'custom/models/eggplant/eggplanttexture.png').resolve()}" in mtl


# ----------------------------------------------------------------------------- the Bridge layout


def _script_runs(path: Path) -> list[dict[str, list[str]]]:
    """Every `main_inference.py` call of a SimplerEnv script, its variables expanded, as {flag: values}."""
    variables: dict[str, str] = {}
    runs = []
    text = path.read_text().replace("\\\n", " ")
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if m := re.fullmatch(r"(\w+)=(\S+)", line):
            variables[m.group(1)] = m.group(2)
            continue
        if "main_inference.py" not in line:
            continue
        line = re.sub(r"\$\{(\w+)\}", lambda m: variables.get(m.group(1), m.group(0)), line)
        words = shlex.split(line.split("main_inference.py", 1)[1].rstrip(";"))
        flags: dict[str, list[str]] = {}
        key = None
        for w in words:
            if w.startswith("--"):
                key = w[2:]
                flags[key] = []
            elif key:
                flags[key].append(w.rstrip(";"))
        runs.append(flags)
    return runs


def test_the_layout_is_simplerenvs_bridge_evaluation():
    """Each task's scene, robot, overlay, robot pose, step limit and object episodes, as every
    Bridge script of SimplerEnv (octo_bridge.sh, rt1x_bridge.sh) runs it."""
    scripts = sorted((simplerenv_source() / "scripts").glob("*bridge*.sh"))
    assert scripts, "no SimplerEnv bridge scripts"
    by_env = {t.env_id: t for t in TASKS.values()}
    seen = set()
    for script in scripts:
        for run in _script_runs(script):
            task = by_env[run["env-name"][0]]
            seen.add((script.name, task.name))
            assert run["scene-name"] == [task.scene], (script.name, task.name)
            assert run["robot"] == [task.robot]
            assert run["rgb-overlay-path"] == [f"ManiSkill2_real2sim/data/{task.overlay}"]
            assert run["robot-init-x"] == [str(task.robot_init_xy[0])] * 2 + ["1"]
            assert run["robot-init-y"] == [str(task.robot_init_xy[1])] * 2 + ["1"]
            assert int(run["max-episode-steps"][0]) == task.max_steps
            assert run["obj-variation-mode"] == ["episode"]
            lo, hi = map(int, run["obj-episode-range"])
            assert (lo, hi - lo) == (0, task.episodes)
            assert (int(run["control-freq"][0]), int(run["sim-freq"][0])) == (CONTROL_FREQ, SIM_FREQ)
    assert {name for _, name in seen} == set(TASKS)
    assert len({s for s, _ in seen}) == len(scripts)


def test_the_preset_runs_the_layout():
    from etts.spec.plan import load_plan

    plan = load_plan("gpu/simpler_widowx")
    for arm in plan.arms.values():
        assert arm.env.type == "simpler" and arm.episodes == 24 and arm.first_episode == 0
        assert arm.tasks in ([], list(TASKS)) and arm.max_steps is None


def test_manifest_reader_tolerates_garbage(tmp_path):
    (tmp_path / "manifest.json").write_text("[1, 2")
    assert read_manifest(tmp_path) == {}
    (tmp_path / "manifest.json").write_text(json.dumps({"python": "/x"}))
    assert read_manifest(tmp_path) == {"python": "/x"}


# ----------------------------------------------------------------------------- etts setup simpler


def test_the_layer_builds_from_its_source_with_a_manifest_the_loader_reads(tmp_path):
    import shutil

    from etts.envs.simpler.install import build_layer

    if not os.path.exists("/usr/include/vulkan/vk_layer.h") or not shutil.which("cc"):
        if os.environ.get("ETTS_REQUIRE_SIMPLER") == "1":
            pytest.fail("no Vulkan headers or C compiler after `etts setup simpler`")
        pytest.skip("needs libvulkan-dev and a C compiler (etts setup simpler installs them)")
    dest = build_layer(tmp_path / "layer")
    manifest = json.loads((dest / "etts_vk_strip_ext.json").read_text())
    layer = manifest["layer"]
    assert layer["name"] == vk.LAYER_NAME and Path(layer["library_path"]).exists()
    assert [e["name"] for e in layer["device_extensions"]] == ["VK_KHR_external_semaphore_fd"]
    symbols = subprocess.run(["nm", "-D", "--defined-only", layer["library_path"]], capture_output=True, text=True).stdout
    exported = {line.split()[-1] for line in symbols.splitlines() if line.strip()}
    assert "vkNegotiateLoaderLayerInterfaceVersion" in exported  # the loader's only entry point
    assert not any(s.startswith("layer_") for s in exported)  # everything else stays private


def test_setup_copies_a_local_source_and_refuses_a_wrong_one_in_one_line(tmp_path, capsys):
    from etts.envs.simpler.install import main, sources

    origin = tmp_path / "origin"
    for name in ("SimplerEnv", "ManiSkill2_real2sim"):
        (origin / name / "pkg").mkdir(parents=True)
        (origin / name / "pkg" / "f.txt").write_text(name)
        (origin / name / "pkg" / "f.txt").chmod(0o444)
    src = sources(tmp_path / "home", str(origin))
    assert (src / "SimplerEnv" / "pkg" / "f.txt").read_text() == "SimplerEnv"
    assert os.access(src / "ManiSkill2_real2sim" / "pkg" / "f.txt", os.W_OK)  # a read-only origin, writable copies
    code = main(["--source", str(tmp_path / "nowhere"), "--home", str(tmp_path / "h"), "--no-system",
                 "--cpu-vulkan", "no", "--skip-check"])
    err = capsys.readouterr().err
    assert code == 2 and "must hold SimplerEnv/ and ManiSkill2_real2sim/" in err and "Traceback" not in err


def test_a_bridge_action_converts_as_simplerenvs_bridge_policies_do():
    from etts.envs.simpler.client import bridge_to_simpler, euler_to_axis_angle

    a = bridge_to_simpler(np.array([0.01, -0.02, 0.03, 0.0, 0.0, 0.0, 0.51]))
    assert a.tolist() == [0.01, -0.02, 0.03, 0.0, 0.0, 0.0, 1.0]  # > 0.5: open (+1)
    assert bridge_to_simpler(np.array([0, 0, 0, 0, 0, 0, 0.5]))[6] == -1.0  # 0.5 is not open
    assert bridge_to_simpler(np.array([0, 0, 0, 0, 0, 0, -0.4]))[6] == -1.0  # a raw bin below 0: close
    np.testing.assert_allclose(euler_to_axis_angle([0.0, 0.0, 0.3]), [0.0, 0.0, 0.3])  # pure yaw
    np.testing.assert_allclose(euler_to_axis_angle([-0.2, 0.0, 0.0]), [-0.2, 0.0, 0.0])
    assert np.linalg.norm(euler_to_axis_angle([3.0, 0.0, 0.0])) == pytest.approx(3.0)
