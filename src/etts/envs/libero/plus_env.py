"""`LiberoPlusEnv`: LIBERO-Plus tasks behind `etts.protocols.Env`, with `LiberoEnv`'s contract.

Task names are `<suite>/<index>` (`libero_object/1396`, see `plus_tasks`); an episode is an index
into the task's bundled init states (LIBERO-Plus evaluates episode 0 of each task). Observations,
actions, rendering and the step limit are `LiberoEnv`'s. What differs at reset:

* the robot category's perturbed initial arm pose is put back after the init state is loaded
  (an init state holds the unperturbed arm of the base task and would overwrite it);
* the instruction is the clean one (`plus_tasks.clean_instruction`);
* sensor noise is applied to every observation of `noise_cameras`, the one returned by `reset`
  included, with the package's kernels at their 256 px (the image is rendered at 256 px, degraded,
  then resized to `image_size`).
"""

from __future__ import annotations

import dataclasses
import sys

import cv2
import numpy as np

from etts.envs.libero import CAMERAS, lean
from etts.envs.libero import plus_sim as sim
from etts.envs.libero import plus_tasks as pt
from etts.envs.libero.env import NOOP, LiberoEnv
from etts.envs.libero.plus import LiberoPlusConfig
from etts.envs.libero.render import SceneRenderer
from etts.envs.libero.scene import Scene
from etts.types import Observation, TaskSpec


class LiberoPlusEnv(LiberoEnv):
    """LIBERO-Plus behind the `Env` protocol (see the module docstring).

    Args:
        config: the env config; `suite`, `category` and `first` select what `tasks()` lists, and
            `reset` accepts any LIBERO-Plus task name.
    """

    def __init__(self, config: LiberoPlusConfig) -> None:
        super().__init__(config)
        self.config: LiberoPlusConfig = config
        sim.load()
        sim.use_assets(config.assets or sim.default_assets())
        self._plus: pt.PlusTask | None = None
        self._noise_renderer: SceneRenderer | None = None
        self._init_qpos: np.ndarray | None = None
        self._scene: tuple[str, ...] | None = None  # pt.scene_key of the built env's task

    def tasks(self) -> list[TaskSpec]:
        """The selected tasks. With `missing_assets: exclude`, tasks lacking files are dropped before
        the first `first` of each (suite, category) are taken, and listed on stderr."""
        cfg = self.config
        suites = pt.parse_list(cfg.suite, pt.SUITES, "env.suite")
        categories = pt.parse_list(cfg.category, pt.CATEGORIES, "env.category")
        exclude = cfg.missing_assets == "exclude"
        candidates = pt.select(suites, categories, 0 if exclude else cfg.first, cfg.first_of)
        chosen: list[pt.PlusTask] = []
        missing: dict[str, list[str]] = {}
        count: dict[tuple[str, str], int] = {}
        for t in candidates:
            group = (t.suite, t.category if cfg.first_of == "category" else "")
            if exclude and cfg.first and count.get(group, 0) >= cfg.first:
                continue
            files = sim.missing_files(t)
            if files:
                missing[t.task_name] = files
                continue
            chosen.append(t)
            count[group] = count.get(group, 0) + 1
        if missing:
            lines = [f"  {name}: {', '.join(files)}" for name, files in missing.items()]
            head = f"{len(missing)} selected LIBERO-Plus tasks need files missing from {sim.asset_root()}"
            if not exclude:
                raise sim.MissingAssets.for_selection(head, lines)
            print(f"{head}; left out (env.missing_assets=exclude):\n" + "\n".join(lines), file=sys.stderr)
        return [self._spec(t) for t in chosen]

    def _spec(self, t: pt.PlusTask) -> TaskSpec:
        info = t.info()
        if t.category == "robot":
            info["robot"] = {**info["robot"], "init_qpos": sim.robot_init_qpos(t.params["robot"]["variant"])}
        return TaskSpec(
            name=t.task_name,
            instruction=pt.clean_instruction(t),
            max_steps=self.config.max_steps or pt.max_steps(t),
            num_episodes=None if self.config.init == "random" else len(pt.init_states(t)),
            info=info,
        )

    def reset(self, task: str, episode: int, seed: int) -> Observation:
        """Resets to `task`'s init state `episode` (or a seeded random placement), restores a
        perturbed arm pose, settles; raises `MissingAssets` listing the files a task lacks."""
        t = pt.lookup(task)
        if task != self._task:
            self._load_plus(t)
        assert self._env is not None
        np.random.seed(np.random.SeedSequence([seed, episode]).generate_state(1)[0])  # samplers and noise
        self._env.reset()
        for robot in self._env.env.robots:
            robot.gripper.current_action = np.zeros(robot.gripper.dof)
        if self.config.init == "bundled":
            states = pt.init_states(t)
            if not 0 <= episode < len(states):
                raise ValueError(f"episode {episode} out of range for {task}: {len(states)} init states")
            self._env.set_init_state(states[episode])
            if self._init_qpos is not None:
                self._restore_arm()
        for _ in range(self.config.settle_steps):
            self._env.step(NOOP)
        self._step, self._done = 0, False
        self._max_steps = self.config.max_steps or pt.max_steps(t)
        return self._observe()

    def close(self) -> None:
        if self._noise_renderer is not None:
            self._noise_renderer.close()
            self._noise_renderer = None
        self._scene = None
        super().close()

    # ------------------------------------------------------------------ internals

    def _restore_arm(self) -> None:
        env = self._env.env
        robot = env.robots[0]
        env.sim.data.qpos[robot._ref_joint_pos_indexes] = self._init_qpos
        env.sim.data.qvel[robot._ref_joint_vel_indexes] = 0.0
        env.sim.forward()

    def _load_plus(self, t: pt.PlusTask) -> None:
        scene = pt.scene_key(t)
        # The same scene (another rewrite of the loaded task) keeps the built env: only the
        # instruction differs, and a reset restores everything else, so the episode runs as in a
        # freshly built env.
        if self._env is None or scene != self._scene:
            self._build_plus(t)
            self._scene = scene
        self._instruction = pt.clean_instruction(t)
        self._plus, self._task = t, t.task_name

    def _build_plus(self, t: pt.PlusTask) -> None:
        from liberoplus.liberoplus.envs import bddl_utils

        self.close()
        missing = sim.missing_files(t)
        if missing:
            raise sim.MissingAssets(t.task_name, sim.asset_root(), missing)
        bddl_dir = pt.package_root() / "bddl_files" / t.suite
        # The package's parser silently falls back to another task's BDDL when parsing fails.
        bddl_utils._core_robosuite_parse_problem(str(bddl_dir / t.bddl_file))
        wrapper = sim.load()
        with sim.plus_robots(), sim.quiet():
            self._env = wrapper.ControlEnv(
                bddl_file_name=str(bddl_dir / t.bddl_name), has_offscreen_renderer=False,
                use_camera_obs=False, hard_reset=False,
            )
        self._env.noise = 0  # the wrapper would degrade robosuite's camera observations, which we do not use
        lean.install(self._env.env)
        model, data = self._env.sim.model._model, self._env.sim.data._data
        if self.config.cameras or self.config.segmentation:
            self._renderer = SceneRenderer(model, data, self.config.image_size, self.config.image_size, self.options)
        if t.category == "noise" and self._noise_cameras() and self.config.image_size != sim.NOISE_SIZE:
            self._noise_renderer = SceneRenderer(model, data, sim.NOISE_SIZE, sim.NOISE_SIZE, self.options)
        self._init_qpos = None
        if t.category == "robot":
            self._init_qpos = np.asarray(sim.robot_init_qpos(t.params["robot"]["variant"]))
        self.scene = Scene(self._env.env)

    def _observe(self) -> Observation:
        obs = super()._observe()
        t = self._plus
        if t is None or t.category != "noise":
            return obs
        noise = int(t.params["noise"]["id"])
        images = dict(obs.images)
        for name in self._noise_cameras():
            images[name] = self._noisy(name, noise)
        return dataclasses.replace(obs, images=images)

    def _noise_cameras(self) -> list[str]:
        return [c for c in self.config.noise_cameras if c in self.config.cameras]

    def _noisy(self, camera: str, noise: int) -> np.ndarray:
        size = self.config.image_size
        renderer = self._noise_renderer or self.renderer
        rgb, _ = renderer.render(renderer.camera_id(CAMERAS[camera]))
        out = sim.apply_noise(rgb, noise) if rgb.shape[0] == sim.NOISE_SIZE else rgb
        if out.shape[0] != size:
            out = cv2.resize(out, (size, size), interpolation=cv2.INTER_AREA)
        return out
