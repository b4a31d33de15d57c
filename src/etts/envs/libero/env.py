"""`LiberoEnv`: one LIBERO task at a time behind `etts.protocols.Env`.

Task names are `<suite>/<index>` (`libero_object/3`); an episode is an init-state index. The
simulator is robosuite's LIBERO env without robosuite's own renderer or camera observables: we
render with `SceneRenderer` (render.py) so that quality knobs and upright images live in one place.

Observation.state is 8 floats (openpi's LIBERO layout): end-effector position (3, world frame,
metres), end-effector orientation as an axis-angle vector (3), gripper finger joint positions (2).
Actions are LIBERO's 7-D OSC_POSE deltas in [-1, 1]: xyz (x0.05 m), rotation (axis-angle,
x0.5 rad), gripper (-1 open, +1 close).
"""

from __future__ import annotations

import os
import re
import time
from typing import Any

import numpy as np

from etts.envs.libero import CAMERAS, SUITE_MAX_STEPS, LiberoConfig, lean, suite_max_steps
from etts.envs.libero.render import RenderOptions, SceneRenderer
from etts.envs.libero.scene import Scene
from etts.types import Observation, StepResult, TaskSpec

NOOP = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])


_SUITES: dict[str, Any] = {}


def _benchmarks() -> dict[str, Any]:
    from libero.libero import benchmark

    return benchmark.get_benchmark_dict()


def get_suite(name: str) -> Any:
    """The (cached) LIBERO benchmark instance of suite `name`."""
    if name not in _SUITES:
        _SUITES[name] = _benchmarks()[name]()
    return _SUITES[name]


_LANGUAGE = re.compile(r"\(:language\s+([^)]*)\)")


def _bddl_language(path: str) -> str | None:
    try:
        with open(path, encoding="utf-8") as f:
            m = _LANGUAGE.search(f.read())
    except OSError:
        return None
    return " ".join(m.group(1).split()) if m else None


def task_instruction(suite: str, idx: int) -> str:
    """The instruction of task `idx` of `suite`, as the policy should be given it.

    LIBERO's benchmark entries carry each task's `language` (what LIBERO's and openpi's evaluation
    loops send). LIBERO-PRO's language and task perturbations (`*_lan`, `*_task`) rewrite the
    `(:language ...)` of the BDDL file while their benchmark entries keep the original task's
    `language`; where a suite's BDDL language differs from its base suite's (`libero_goal_lan`
    against `libero_goal`), the rewrite is the perturbation, and it is returned. Elsewhere the
    benchmark's `language` is.
    """
    from libero.libero import get_libero_path

    spec = get_suite(suite).get_task(idx)
    base = next((b for b in sorted(SUITE_MAX_STEPS, key=len, reverse=True) if suite.startswith(b + "_")), None)
    if base is None:
        return str(spec.language)
    root = get_libero_path("bddl_files")
    mine = _bddl_language(os.path.join(root, spec.problem_folder, spec.bddl_file))
    original = _bddl_language(os.path.join(root, base, spec.bddl_file))
    if mine and original is not None and mine.lower() != original.lower():
        return mine
    return str(spec.language)


def parse_task(name: str) -> tuple[str, int]:
    """Splits `suite/index`, checking both against the installed benchmark."""
    suites = _benchmarks()
    suite, _, idx = name.partition("/")
    if suite not in suites:
        raise ValueError(f"unknown LIBERO suite {suite!r} in task {name!r}; valid suites: {', '.join(suites)}")
    n = get_suite(suite).n_tasks
    if not idx.isdigit() or int(idx) >= n:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(f'{suite}/{i}' for i in range(n))}")
    return suite, int(idx)


def quat_to_axis_angle(quat_xyzw: np.ndarray) -> np.ndarray:
    """robosuite quaternion (x, y, z, w) -> axis-angle vector (as openpi's LIBERO state)."""
    q = np.asarray(quat_xyzw, dtype=np.float64).copy()
    q[3] = np.clip(q[3], -1.0, 1.0)
    den = np.sqrt(1.0 - q[3] * q[3])
    if den < 1e-9:
        return np.zeros(3)
    return q[:3] * 2.0 * np.arccos(q[3]) / den


class LiberoEnv:
    """LIBERO behind the `Env` protocol. See the module docstring for spaces and conventions.

    Args:
        config: the env config; `config.suite` is the suite `tasks()` lists, but `reset` accepts
            any installed suite's task names.
    """

    def __init__(self, config: LiberoConfig) -> None:
        self.config = config
        self.options = RenderOptions(
            msaa=config.msaa,
            shadow_size=config.shadow_size,
            shadows=config.shadows,
            reflections=config.reflections,
            skybox=config.skybox,
            mesh_detail=config.mesh_detail,
        )
        self._task: str | None = None
        self._env: Any = None
        self._renderer: SceneRenderer | None = None
        #: seconds the latest step spent in physics and in each camera's render (`etts bench step`)
        self.last_timings: dict[str, float] = {}
        self.scene: Scene | None = None
        self._step = 0
        self._max_steps = 0
        self._done = False
        self._instruction = ""

    # ------------------------------------------------------------------ Env protocol

    def tasks(self) -> list[TaskSpec]:
        suite = self._suite(self.config.suite)
        return [
            TaskSpec(
                name=f"{self.config.suite}/{i}",
                instruction=task_instruction(self.config.suite, i),
                max_steps=self.config.max_steps or suite_max_steps(self.config.suite),
                num_episodes=None if self.config.init == "random" else len(suite.get_task_init_states(i)),
            )
            for i in range(suite.n_tasks)
        ]

    def reset(self, task: str, episode: int, seed: int) -> Observation:
        """Resets to `task`'s init state `episode` (or a seeded random placement) and settles."""
        suite_name, idx = parse_task(task)
        if task != self._task:
            self._load(task, suite_name, idx)
        assert self._env is not None
        np.random.seed(np.random.SeedSequence([seed, episode]).generate_state(1)[0])  # robosuite samplers
        self._env.reset()
        for robot in self._env.env.robots:  # hard resets rebuild the gripper; ours must zero its ramp state
            robot.gripper.current_action = np.zeros(robot.gripper.dof)
        if self.config.init == "bundled":
            states = self._suite(suite_name).get_task_init_states(idx)
            if not 0 <= episode < len(states):
                raise ValueError(f"episode {episode} out of range for {task}: {len(states)} init states")
            self._env.set_init_state(states[episode])
        for _ in range(self.config.settle_steps):
            self._env.step(NOOP)
        self._step, self._done = 0, False
        self._max_steps = self.config.max_steps or suite_max_steps(suite_name)
        return self._observe()

    def step(self, action: np.ndarray) -> StepResult:
        """Applies one 7-D OSC_POSE delta action; done on success or at the step limit."""
        if self._env is None:
            raise RuntimeError("step() before reset()")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (7,):
            raise ValueError(f"LIBERO actions are 7-D (xyz, rotation, gripper), got shape {a.shape}")
        t0 = time.perf_counter()
        _, reward, success, _ = self._env.step(np.clip(a, -1.0, 1.0))
        self.last_timings = {"physics": time.perf_counter() - t0}
        self._step += 1
        success = bool(success)
        self._done = self._done or success or self._step >= self._max_steps
        return StepResult(
            observation=self._observe(),
            reward=float(reward),
            done=self._done,
            success=success,
            info={"task": self._task, "step": self._step, "max_steps": self._max_steps},
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._env is not None:
            self._env.close()
            self._env = None
        self._task = None

    # ------------------------------------------------------------------ internals

    @property
    def raw(self) -> Any:
        """The underlying robosuite env (for scripted experts and tests)."""
        return self._env.env if self._env is not None else None

    @property
    def renderer(self) -> SceneRenderer:
        assert self._renderer is not None, "reset() first"
        return self._renderer

    def _suite(self, name: str) -> Any:
        return get_suite(name)

    def _load(self, task: str, suite_name: str, idx: int) -> None:
        from libero.libero import get_libero_path
        from libero.libero.envs.env_wrapper import ControlEnv

        self.close()
        spec = self._suite(suite_name).get_task(idx)
        bddl = os.path.join(get_libero_path("bddl_files"), spec.problem_folder, spec.bddl_file)
        # Our renderer replaces robosuite's; hard_reset=False keeps one model (and GL context) per task.
        self._env = ControlEnv(
            bddl_file_name=bddl, has_offscreen_renderer=False, use_camera_obs=False, hard_reset=False
        )
        lean.install(self._env.env)
        sim = self._env.sim
        if self.config.cameras or self.config.segmentation:
            self._renderer = SceneRenderer(
                sim.model._model, sim.data._data, self.config.image_size, self.config.image_size, self.options
            )
        self.scene = Scene(self._env.env)
        self._instruction = task_instruction(suite_name, idx)
        self._task = task

    def _observe(self) -> Observation:
        env, renderer, scene = self._env.env, self._renderer, self.scene
        assert scene is not None
        images, cameras = {}, {}
        timings = self.last_timings
        for name in self.config.cameras:
            assert renderer is not None
            t0 = time.perf_counter()
            cid = renderer.camera_id(CAMERAS[name])
            rgb, depth = renderer.render(cid, depth=self.config.depth)
            timings[f"render/{name}"] = time.perf_counter() - t0
            images[name] = rgb
            cameras[name] = renderer.camera_model(cid, depth)
        robot = env.robots[0]
        eef_pos = np.array(env.sim.data.site_xpos[robot.eef_site_id])
        eef_quat = _eef_quat_xyzw(env)
        gripper = np.array(env.sim.data.qpos[robot._ref_gripper_joint_pos_indexes])
        state = np.concatenate([eef_pos, quat_to_axis_angle(eef_quat), gripper]).astype(np.float32)
        privileged: dict[str, Any] = scene.state()
        eef_mat = np.array(env.sim.data.site_xmat[robot.eef_site_id]).reshape(3, 3)  # what OSC rotates
        privileged.update(eef_pos=eef_pos, eef_quat=eef_quat, eef_mat=eef_mat, gripper_qpos=gripper)
        privileged["gripper_qvel"] = np.array(env.sim.data.qvel[robot._ref_gripper_joint_vel_indexes])
        privileged["eef_vel"] = np.array(robot._hand_vel)  # m/s (robot base frame): a stalled descent reads ~0
        privileged["joint_pos"] = np.array(env.sim.data.qpos[robot._ref_joint_pos_indexes])
        privileged["sim_state"] = env.sim.get_state().flatten()
        if self.config.segmentation and renderer is not None:
            privileged["segmentation"] = scene.segmentation(renderer.segment(renderer.camera_id(CAMERAS["agentview"])))
        return Observation(
            images=images,
            state=state,
            instruction=self._instruction,
            step=self._step,
            cameras=cameras,
            privileged=privileged,
        )


def _eef_quat_xyzw(env: Any) -> np.ndarray:
    """The end-effector orientation as robosuite reports it (`robot0_eef_quat`, x y z w)."""
    import robosuite.utils.transform_utils as T

    robot = env.robots[0]
    return np.asarray(T.convert_quat(env.sim.data.get_body_xquat(robot.robot_model.eef_name), to="xyzw"))
