"""openpi's LIBERO evaluation loop, as a client of any openpi-protocol server (`etts serve`).

The loop of openpi's `examples/libero/main.py`, with its defaults: one `WebsocketClientPolicy`
connection for every episode and no reset message; per task the bundled init states in order;
`num_steps_wait` (10) no-op steps (gripper open) before the policy acts; LIBERO's bottom-up renders
rotated by 180 degrees and resized with padding to `resize_size` (224); the state as end-effector
position, axis-angle and gripper qpos; a new chunk every `replan_steps` (5) actions, asserting the
reply holds that many; success when the env reports done; `max_steps` (the suite's) plus the wait
steps per episode; an exception ends the episode as a failure.

The simulator is `LiberoEnv` (the one `etts run` uses) at openpi's render resolution (256) with
its reset-time settle steps off, seen through `RawLiberoView`: robosuite's observation keys and
bottom-up image rows. Scenes and physics are those of `etts run`, so the two can be compared on the
same tasks and init states; the view's `set_init_state` takes the init state's index (resolved to
the same bundled state). It renders as LIBERO's own env does (`render: libero`, the settings of
`etts.envs.libero.LIBERO_RENDER`: 4x MSAA, shadow maps, full meshes), which costs several times
the simplified render of `etts run`'s default (`render: simplified`).

    etts serve libero_object_default --arm base --port 8000 &
    python -m etts.serve.libero_client --port 8000 --suite libero_object --trials 2

LIBERO-Plus tasks run through the same loop: `--plus-tasks libero_goal/1109,libero_goal/1111`
names them, `--from-config CONFIG` takes an `etts run` config's tasks and init states
(`first_episode`, `episodes`; the default's: init state 0 of each of its rewrites). The prompt is
the task's instruction as `etts run` gives it (`plus_tasks.clean_instruction`: a `language` task's
rewrite), the step limit its suite's, and the simulator `LiberoPlusEnv` seen through
`RawLiberoPlusView`, one env for every task (the rewrites of one task share its built scene).
Episode lines name LIBERO-Plus tasks in full (`"task": "libero_goal/1109"`), LIBERO ones by index
with their `suite`, so that `compare` pairs them with the store's episodes:

    etts serve default --arm base --port 8000 &
    python -m etts.serve.libero_client --port 8000 --from-config default --out loop_base.jsonl

Its settings are `ClientConfig` (a flag per setting, `--config FILE.yaml`, `--set key=value`);
`--compare STORE ARM=EPISODES.jsonl ...` prints the table of `compare` instead.
"""

from __future__ import annotations

import collections
import json
import logging
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from etts.command import Indices, index_list, parse_command
from etts.config import ConfigError, knob, show

log = logging.getLogger("etts.libero_client")
DUMMY_ACTION = [0.0] * 6 + [-1.0]  # openpi's LIBERO_DUMMY_ACTION: no motion, gripper open


@dataclass
class LoopArgs:
    """openpi's `Args` (defaults as in its LIBERO example) plus which tasks to run.

    Attributes:
        host: server host (openpi: 0.0.0.0; loopback here).
        port: server port.
        resize_size: images are resized with padding to this square size.
        replan_steps: actions executed from each chunk before asking again.
        task_suite_name: LIBERO suite (with `plus_tasks`: theirs, for the record).
        num_steps_wait: no-op steps at the start of each episode.
        num_trials_per_task: init states per task (openpi: 50).
        seed: env seed (openpi: 7).
        resolution: render size (openpi's `LIBERO_ENV_RESOLUTION`).
        tasks: task indices to run (empty: all, as openpi).
        plus_tasks: LIBERO-Plus task names (`libero_goal/1109`) to run instead of the suite's tasks.
        first_trial: the first init state of each task (openpi: 0).
        max_steps: steps per episode after the wait steps (0: the suite's, as openpi).
        render: `libero` (LIBERO's own render settings, as openpi's loop sees them) or `simplified`
            (the `libero` env's defaults, what `etts run` renders).
    """

    host: str = "127.0.0.1"
    port: int = 8000
    resize_size: int = 224
    replan_steps: int = 5
    task_suite_name: str = "libero_object"
    num_steps_wait: int = 10
    num_trials_per_task: int = 50
    seed: int = 7
    resolution: int = 256
    tasks: list[int] = field(default_factory=list)
    plus_tasks: list[str] = field(default_factory=list)
    first_trial: int = 0
    max_steps: int = 0
    render: Literal["libero", "simplified"] = "libero"


def plus_task_list(value: str | list[str], key: str = "plus_tasks") -> list[str]:
    """The LIBERO-Plus task names `value` gives (a comma list or a list), each `<suite>/<index>`
    with a LIBERO-Plus suite; raises `ConfigError` naming `key`. (Indices are checked when the
    task index is read: `plus_tasks.lookup`.)"""
    from etts.envs.libero.plus_tasks import SUITES

    parts = value.split(",") if isinstance(value, str) else list(value)
    names = [str(p).strip() for p in parts if str(p).strip()]
    for name in names:
        suite, _, index = name.partition("/")
        if suite not in SUITES or not index.isdigit():
            raise ConfigError(f"{key}: {show(name)} is not a LIBERO-Plus task <suite>/<index> "
                              f"(suites: {', '.join(SUITES)}; e.g. libero_goal/1109)")
    return names


@dataclass
class ClientConfig:
    """`python -m etts.serve.libero_client` (flags, `--config FILE.yaml` or `--set`); the defaults
    are `LoopArgs`' (openpi's)."""

    host: str = knob(LoopArgs.host, doc="server host")
    port: int = knob(LoopArgs.port, ge=1, le=65535, doc="server port")
    suite: str = knob(LoopArgs.task_suite_name, doc="LIBERO suite")
    trials: int | None = knob(None, ge=1, doc=f"init states per task (default: {LoopArgs.num_trials_per_task}, "
                              "or the config's episodes with --from-config)")
    tasks: Indices = field(default="", metadata={"doc": "comma-separated task indices (default: all)"})
    plus_tasks: str | list[str] = field(default="", metadata={
        "doc": "comma-separated LIBERO-Plus tasks to run instead of the suite's (libero_goal/1109,libero_goal/1111)"})
    from_config: str = knob("", doc="run an `etts run` config's tasks on its init states (first_episode, episodes)")
    first_trial: int | None = knob(None, ge=0, doc="first init state of each task (default: 0, "
                                   "or the config's first_episode with --from-config)")
    max_steps: int | None = knob(None, ge=1, doc="steps per episode after the wait steps (default: the suite's)")
    replan_steps: int = knob(LoopArgs.replan_steps, ge=1, doc="actions executed from each chunk before asking again")
    out: str = knob("", doc="write one JSON line per episode here")
    resize_size: int = knob(LoopArgs.resize_size, ge=1, doc="images are resized with padding to this square size")
    num_steps_wait: int = knob(LoopArgs.num_steps_wait, ge=0, doc="no-op steps at the start of each episode")
    seed: int = knob(LoopArgs.seed, doc="env seed")
    resolution: int = knob(LoopArgs.resolution, ge=16, le=1024, doc="render size")
    render: Literal["libero", "simplified"] = field(default=LoopArgs.render, metadata={
        "doc": "libero: LIBERO's own render settings (openpi's loop); simplified: etts run's (faster)"})

    def __post_init__(self) -> None:
        tasks, plus = index_list(self.tasks, "tasks"), plus_task_list(self.plus_tasks)
        if tasks and plus:
            raise ConfigError("tasks (LIBERO task indices) and plus_tasks (LIBERO-Plus tasks): give one")
        if self.from_config and (tasks or plus):
            raise ConfigError("from_config takes the config's tasks: drop tasks and plus_tasks")

    def loop_args(self) -> LoopArgs:
        """The loop's arguments (reads `from_config`'s config; raises `ConfigError` for a bad one)."""
        suite, tasks, plus = self.suite, index_list(self.tasks, "tasks"), plus_task_list(self.plus_tasks)
        first, trials, max_steps = 0, LoopArgs.num_trials_per_task, self.max_steps or 0
        if self.from_config:
            suite, tasks, plus, first, trials, config_steps = config_episodes(self.from_config)
            max_steps = self.max_steps or config_steps
        if plus:  # the suite(s) of the tasks run, as the printed arguments say
            suite = ",".join(dict.fromkeys(t.partition("/")[0] for t in plus))
        return LoopArgs(host=self.host, port=self.port, resize_size=self.resize_size, replan_steps=self.replan_steps,
                        task_suite_name=suite, num_steps_wait=self.num_steps_wait,
                        num_trials_per_task=trials if self.trials is None else self.trials, seed=self.seed,
                        resolution=self.resolution, render=self.render, tasks=tasks, plus_tasks=plus,
                        first_trial=first if self.first_trial is None else self.first_trial, max_steps=max_steps)


def config_episodes(config: str) -> tuple[str, list[int], list[str], int, int, int]:
    """What an `etts run` config evaluates, as the loop's arguments: (LIBERO suite, LIBERO task
    indices, LIBERO-Plus tasks, first init state, init states per task, step limit or 0).

    A `libero_plus` config must list its tasks; a `libero` config's tasks (none: all) must be of its suite."""
    from etts.envs.libero import LiberoConfig
    from etts.spec.plan import load_plan

    cfg = load_plan(config).base
    env = cfg.env
    if not isinstance(env, LiberoConfig) or env.type not in ("libero", "libero_plus"):
        raise ConfigError(f"from_config: {config} runs env {env.type!r}; the loop runs libero and libero_plus configs")
    steps = cfg.max_steps or env.max_steps
    if env.type == "libero_plus":
        if not cfg.tasks:
            raise ConfigError(f"from_config: {config} lists no tasks (it runs its env's selection); name them with plus_tasks")
        return env.suite, [], plus_task_list(cfg.tasks, f"{config}: tasks"), cfg.first_episode, cfg.episodes, steps
    bad = [t for t in cfg.tasks if t.partition("/")[0] != env.suite or not t.partition("/")[2].isdigit()]
    if bad:
        raise ConfigError(f"from_config: {config}'s tasks {bad} are not tasks of its suite {env.suite}")
    tasks = [int(t.partition("/")[2]) for t in cfg.tasks]
    return env.suite, tasks, [], cfg.first_episode, cfg.episodes, steps


def render_settings(render: str) -> dict[str, Any]:
    """The `LiberoConfig` keys of a `render` choice (`libero`: `LIBERO_RENDER`; `simplified`: none)."""
    from etts.envs.libero import LIBERO_RENDER

    if render not in ("libero", "simplified"):
        raise ConfigError(f"render: {show(render)} is not one of libero, simplified")
    return dict(LIBERO_RENDER) if render == "libero" else {}


class RawLiberoView:
    """`LiberoEnv` with robosuite's observation dict (bottom-up images) and `(obs, r, done, info)` steps.

    Args:
        task: `<suite>/<index>`.
        resolution: image height and width.
        seed: env seed (robosuite's placement samplers).
        horizon: env steps before the env stops an episode (above the loop's own limit).
        render: `libero` (LIBERO's own render settings) or `simplified` (the env's defaults).
    """

    def __init__(self, task: str, resolution: int, seed: int, horizon: int, render: str = LoopArgs.render) -> None:
        from etts.envs.libero import LiberoConfig

        self.task, self.seed = task, seed
        self.env = LiberoConfig(suite=task.split("/")[0], image_size=resolution, settle_steps=0,
                                max_steps=horizon, **render_settings(render)).build()

    def reset(self) -> None:
        """openpi resets before setting the init state; `set_init_state` does both here."""

    def set_init_state(self, index: int) -> dict[str, Any]:
        return self._raw(self.env.reset(self.task, index, self.seed))

    def step(self, action: list[float]) -> tuple[dict[str, Any], float, bool, dict[str, Any]]:
        res = self.env.step(np.asarray(action))
        return self._raw(res.observation), res.reward, res.success, res.info

    def close(self) -> None:
        self.env.close()

    @staticmethod
    def _raw(obs: Any) -> dict[str, Any]:
        p = obs.privileged
        return {
            "agentview_image": obs.images["agentview"][::-1],  # GL rows run bottom-up
            "robot0_eye_in_hand_image": obs.images["wrist"][::-1],
            "robot0_eef_pos": np.array(p["eef_pos"]),
            "robot0_eef_quat": np.array(p["eef_quat"]),  # x y z w
            "robot0_gripper_qpos": np.array(p["gripper_qpos"]),
        }


class RawLiberoPlusView(RawLiberoView):
    """`LiberoPlusEnv` seen as `RawLiberoView` sees `LiberoEnv`, one env for every task: set `task`
    before an episode (`LiberoPlusEnv.reset` switches to it; the rewrites of one task share its
    built scene).

    Args:
        tasks: the LIBERO-Plus tasks it will run (`libero_goal/1109`); `task` starts at the first.
        resolution: image height and width.
        seed: env seed (robosuite's placement samplers).
        horizon: env steps before the env stops an episode (above the loop's own limit).
        render: `libero` (LIBERO's own render settings) or `simplified` (the env's defaults).
    """

    def __init__(self, tasks: list[str], resolution: int, seed: int, horizon: int, render: str = LoopArgs.render) -> None:
        from etts.envs.libero import plus_tasks as pt
        from etts.envs.libero.plus import LiberoPlusConfig

        found = [pt.lookup(t) for t in tasks]
        self.task, self.seed = found[0].task_name, seed
        self.env = LiberoPlusConfig(suite=",".join(dict.fromkeys(t.suite for t in found)),
                                    category=",".join(dict.fromkeys(t.category for t in found)),
                                    image_size=resolution, settle_steps=0, max_steps=horizon,
                                    **render_settings(render)).build()


def _quat2axisangle(quat: np.ndarray) -> np.ndarray:
    from etts.envs.libero.env import quat_to_axis_angle

    return quat_to_axis_angle(quat)


def run_episode(client: Any, env: RawLiberoView, init: int, prompt: str, max_steps: int, args: LoopArgs) -> dict[str, Any]:
    """One episode of openpi's loop; returns success, steps, chunk lengths and any exception."""
    from openpi_client import image_tools

    env.reset()
    plan: collections.deque = collections.deque()
    obs = env.set_init_state(init)
    t, done, error, chunks, t0 = 0, False, None, [], time.monotonic()
    while t < max_steps + args.num_steps_wait:
        try:
            if t < args.num_steps_wait:  # objects drop into place
                obs, _, done, _ = env.step(DUMMY_ACTION)
                t += 1
                continue
            img = np.ascontiguousarray(obs["agentview_image"][::-1, ::-1])  # rotate 180 degrees
            wrist = np.ascontiguousarray(obs["robot0_eye_in_hand_image"][::-1, ::-1])
            img = image_tools.convert_to_uint8(image_tools.resize_with_pad(img, args.resize_size, args.resize_size))
            wrist = image_tools.convert_to_uint8(image_tools.resize_with_pad(wrist, args.resize_size, args.resize_size))
            if not plan:
                element = {
                    "observation/image": img,
                    "observation/wrist_image": wrist,
                    "observation/state": np.concatenate(
                        (obs["robot0_eef_pos"], _quat2axisangle(obs["robot0_eef_quat"]), obs["robot0_gripper_qpos"])
                    ),
                    "prompt": str(prompt),
                }
                chunk = client.infer(element)["actions"]
                chunks.append(len(chunk))
                assert len(chunk) >= args.replan_steps, (
                    f"We want to replan every {args.replan_steps} steps, but policy only predicts {len(chunk)} steps."
                )
                plan.extend(chunk[: args.replan_steps])
            action = plan.popleft()
            obs, _, done, _ = env.step(action.tolist())
            if done:
                break
            t += 1
        except Exception as e:  # openpi logs it and ends the episode as a failure
            error = f"{type(e).__name__}: {e}"
            log.error("caught exception: %s", error)
            break
    return {"success": bool(done), "steps": t, "chunks": chunks, "error": error, "seconds": time.monotonic() - t0}


def run_loop(args: LoopArgs, on_episode: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """openpi's `eval_libero`: every task's first `num_trials_per_task` init states (from
    `first_trial`), one connection; the LIBERO-Plus tasks `plus_tasks` instead when given.

    `on_episode(result)` runs after each episode (e.g. to write it out as it comes)."""
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    from etts.envs.libero import plus_tasks as pt
    from etts.envs.libero import suite_max_steps
    from etts.envs.libero.env import get_suite

    np.random.seed(args.seed)
    plus = [pt.lookup(name) for name in args.plus_tasks]  # a bad name fails before connecting
    client = WebsocketClientPolicy(args.host, args.port)
    results: list[dict[str, Any]] = []

    def run_task(env: RawLiberoView, label: int | str, prompt: str, max_steps: int, n_states: int,
                 extra: dict[str, Any]) -> None:
        for episode in range(args.first_trial, min(args.first_trial + args.num_trials_per_task, n_states)):
            res = run_episode(client, env, episode, prompt, max_steps, args)
            res.update(task=label, episode=episode, **extra)
            log.info("task %s episode %d: %s", label, episode, res)
            results.append(res)
            if on_episode is not None:
                on_episode(res)

    if plus:
        steps = [args.max_steps or pt.max_steps(t) for t in plus]
        view = RawLiberoPlusView([t.task_name for t in plus], args.resolution, args.seed,
                                 max(steps) + 2 * args.num_steps_wait, args.render)
        try:
            for t, max_steps in zip(plus, steps, strict=True):
                view.task = t.task_name
                run_task(view, t.task_name, pt.clean_instruction(t), max_steps, len(pt.init_states(t)), {})
        finally:
            view.close()
        return results
    suite = get_suite(args.task_suite_name)
    max_steps = args.max_steps or suite_max_steps(args.task_suite_name)
    for task_id in args.tasks or range(suite.n_tasks):
        task = suite.get_task(task_id)
        env = RawLiberoView(f"{args.task_suite_name}/{task_id}", args.resolution, args.seed,
                            max_steps + 2 * args.num_steps_wait, args.render)
        try:
            run_task(env, task_id, task.language, max_steps, len(suite.get_task_init_states(task_id)),
                     {"suite": args.task_suite_name})
        finally:
            env.close()
    return results


def summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Episodes, successes, success rate, episodes that raised."""
    n = len(results)
    wins = sum(r["success"] for r in results)
    return {"episodes": n, "successes": wins, "success_rate": wins / n if n else float("nan"),
            "errors": sum(r["error"] is not None for r in results)}


def episode_task(record: dict[str, Any], suite: str = "libero_object") -> str:
    """The task name of an episode line: a full name as written (`libero_goal/1109`), or a LIBERO
    task index with the line's `suite` (lines written without one: `suite`)."""
    task = record["task"]
    if isinstance(task, str) and "/" in task:
        return task
    return f"{record.get('suite', suite)}/{task}"


def compare(store: str, runs: dict[str, str], suite: str = "libero_object") -> str:
    """A markdown table: per arm, success of `etts run` (the store) and of the openpi loop (its
    JSON lines) on the same (task, init state) pairs. Lines name their task in full or by index
    (`episode_task`; `suite` is that of index-only lines without a `suite`).

    Every sample counts: each seed of a store run with `repeats`, and each line of several loop
    files (`ARM=a.jsonl,b.jsonl`). The last column pairs episodes one to one, so it is given only
    when each (task, init state) has one sample on each side."""
    from etts.eval.store.reader import read_run

    lines = ["| arm | episodes | `etts run` | openpi loop | difference (points) | both / only run / only loop |",
             "|---|---|---|---|---|---|"]
    with read_run(store) as run:
        for arm, paths in runs.items():
            ran: dict[tuple[str, int], list[bool]] = {}
            for e in run.episodes(arm):
                ran.setdefault((e.task, e.episode), []).append(bool(e.success))
            loop: dict[tuple[str, int], list[bool]] = {}
            for path in paths.split(","):
                with open(path) as f:
                    for r in map(json.loads, f):
                        loop.setdefault((episode_task(r, suite), int(r["episode"])), []).append(bool(r["success"]))
            keys = sorted(ran.keys() & loop.keys())
            a, na = sum(sum(ran[k]) for k in keys), sum(len(ran[k]) for k in keys)
            b, nb = sum(sum(loop[k]) for k in keys), sum(len(loop[k]) for k in keys)
            diff = 100 * (b / max(nb, 1) - a / max(na, 1))
            if all(len(ran[k]) == len(loop[k]) == 1 for k in keys):
                both = sum(ran[k][0] and loop[k][0] for k in keys)
                pairs = f"{both} / {a - both} / {b - both}"
            else:
                pairs = "– (several samples per episode)"
            lines.append(f"| {arm} | {len(keys)} | {a}/{na} ({100 * a / max(na, 1):.0f} %) | "
                         f"{b}/{nb} ({100 * b / max(nb, 1):.0f} %) | {diff:+.0f} | {pairs} |")
    return "\n".join(lines)


PROG = "python -m etts.serve.libero_client"


def client_args(argv: list[str]) -> ClientConfig:
    """The client's settings from its arguments; exits 2 naming a bad key or value."""
    return parse_command(PROG, (__doc__ or "").split("\n")[0] + " `--compare STORE ARM=EPISODES.jsonl[,MORE.jsonl] ...` "
                         "prints the table against an `etts run` store instead.", ClientConfig, argv)


def main(argv: list[str] | None = None) -> int:
    """`python -m etts.serve.libero_client [--port P] [--suite S] [--trials N] [--tasks 0,1] [--out F]`
    (`--plus-tasks libero_goal/1109,...` or `--from-config CONFIG` for LIBERO-Plus tasks), or
    `--compare STORE ARM=EPISODES.jsonl ...` to print the table against an `etts run` store."""
    if argv is None:
        argv = sys.argv[1:]
    if argv[:1] == ["--compare"]:
        store, *pairs = argv[1:]
        print(compare(store, dict(p.split("=", 1) for p in pairs)))
        return 0
    a = client_args(argv)
    try:
        args = a.loop_args()
        if args.plus_tasks:  # an index past the suite's tasks, or LIBERO-Plus not installed
            from etts.envs.libero.plus_tasks import lookup

            for name in args.plus_tasks:
                lookup(name)
    except (ConfigError, ValueError, OSError, ImportError) as e:  # a bad --from-config or task
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    out = open(a.out, "w") if a.out else None  # noqa: SIM115 - written episode by episode

    def write(res: dict[str, Any]) -> None:
        if out is not None:
            out.write(json.dumps(res) + "\n")
            out.flush()

    try:
        results = run_loop(args, write)
    finally:
        if out is not None:
            out.close()
    print(json.dumps({"args": asdict(args), **summary(results)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
