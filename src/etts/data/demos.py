"""Expert demonstrations in LIBERO's robomimic-style HDF5 layout, with E-CoT reasoning labels.

One file per task, named like LIBERO's (`<task_name>_demo.hdf5`)::

    data/                       attrs: problem_info, env_args, bddl_file_name, total, etts_upright
      demo_<i>/                 attrs: num_samples, attempt, seed, init="random"
        actions    (T, 7)       float64, OSC_POSE deltas
        states     (T, S)       flattened MuJoCo states
        rewards, dones (T,)
        robot_states (T, 9)     gripper qpos (2), eef pos (3), eef quat xyzw (4)
        obs/agentview_rgb, obs/eye_in_hand_rgb (T, H, W, 3) uint8
        obs/ee_pos (T, 3), obs/ee_ori (T, 3), obs/ee_states (T, 6), obs/gripper_states (T, 2),
        obs/joint_states (T, 7)
        reasoning  (T,)         JSON strings of the E-CoT fields (see labels.py)
                                demo attrs also: noise (DART), takeover (policy checkpoint), partial
                                (1: only the first --record-steps expert steps after a takeover)

Our images are upright (`etts_upright=1`); official LIBERO files store OpenGL's bottom-up rows and
`read_demos` flips them, so both load the same way. Demos start from random placements sampled from
the task's BDDL regions (never the bundled evaluation init states). Writing is resumable: attempts
already in the file are skipped.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from etts.envs.libero import LiberoConfig
from etts.protocols import ReasoningPolicy


@dataclass
class Demo:
    """One demonstration read back from a file."""

    name: str
    actions: np.ndarray
    obs: dict[str, np.ndarray]
    states: np.ndarray | None
    reasoning: list[dict[str, Any]] | None


def _h5py() -> Any:
    try:
        import h5py
    except ImportError as e:  # pragma: no cover - installed with the extra
        raise ImportError("writing LIBERO demos needs h5py: pip install 'etts[libero]'") from e
    return h5py


#: checkpoint -> the policy that drives before the expert takes over
PolicyLoader = Callable[[str], ReasoningPolicy]

_PREFIX_POLICIES: dict[str, ReasoningPolicy] = {}


def policy_prefix(
    checkpoint: str, max_steps: int, attempt: int, seed: int, min_steps: int = 0,
    load_policy: PolicyLoader | None = None,
) -> Any:
    """A `run_episode` prefix: the policy `load_policy(checkpoint)` (sampling) drives for min_steps..max_steps steps.

    `load_policy` is passed in by the caller (`etts data demos` passes the embedded policy's
    loader), so that data building does not depend on the policies. It must be picklable (a
    module-level function): demos are recorded in spawned worker processes.
    """
    from etts.types import Prompt

    if load_policy is None:
        raise ValueError("a takeover needs load_policy: a function from a checkpoint to the policy that drives first")
    if checkpoint not in _PREFIX_POLICIES:  # one load per worker process
        _PREFIX_POLICIES[checkpoint] = load_policy(checkpoint)
    policy = _PREFIX_POLICIES[checkpoint]
    rng = np.random.default_rng([seed, attempt, 11])
    steps = int(rng.integers(min(min_steps, max_steps), max_steps + 1))

    def run(env: Any, obs: Any) -> tuple[Any, bool]:
        policy.reset()
        prompt = Prompt(obs.instruction)
        for _ in range(steps):
            trace = policy.sample_reasoning(obs, prompt, 1, rng)[0]
            result = env.step(policy.sample_actions(obs, prompt, trace, 1, rng)[0])
            obs = result.observation
            if result.done:
                return obs, True
        return obs, False

    return run


def record_attempt(
    env: Any, task: str, attempt: int, seed: int, noise: float = 0.0, takeover: str = "", takeover_steps: int = 0,
    record_steps: int = 0, takeover_min: int = 0, load_policy: PolicyLoader | None = None,
) -> dict[str, Any]:
    """Worker side: one expert episode from a random reset; arrays ready to write (or a failure).

    With `takeover` (a policy checkpoint, loaded by `load_policy`), that policy drives for a random
    `takeover_min`..`takeover_steps` steps first and the expert's recovery from there is what gets
    recorded. `record_steps` > 0 keeps only the first that many expert steps, whether or not the
    expert would have finished: labelled states where the policy went, not whole demonstrations
    (their labels still look `labels.FUTURE` steps ahead along the expert's own path).
    """
    from etts.envs.libero.expert import run_episode
    from etts.envs.libero.labels import FUTURE, label_episode

    prefix = policy_prefix(takeover, takeover_steps, attempt, seed, takeover_min, load_policy) if takeover else None
    horizon = record_steps + FUTURE if record_steps else 0
    r = run_episode(env, task, attempt, seed, record=True, noise=noise, prefix=prefix, max_steps=horizon)
    out: dict[str, Any] = {"task": task, "attempt": attempt, "seed": seed, "noise": noise, "takeover": takeover,
                           "success": r["success"], "steps": r["steps"]}
    keep = bool(r["success"]) or (record_steps > 0 and r["steps"] > 0)
    if not keep:
        return out
    obs, raw = r["observations"], env.raw
    labels = label_episode(obs, r["actions"], r["infos"])
    if record_steps:
        n = min(record_steps, len(obs))
        out["partial"] = not r["success"] or n < len(obs)  # a recovery that finished within N steps is whole
        obs, labels, r["actions"] = obs[:n], labels[:n], r["actions"][:n]
    state = np.stack([o.state for o in obs])
    out["arrays"] = {
        "actions": r["actions"],
        "states": np.stack([o.privileged["sim_state"] for o in obs]),
        "rewards": np.r_[np.zeros(len(obs) - 1), float(not out.get("partial"))],
        "dones": np.r_[np.zeros(len(obs) - 1, np.uint8), int(not out.get("partial"))].astype(np.uint8),
        "robot_states": np.stack([np.r_[o.privileged["gripper_qpos"], o.privileged["eef_pos"], o.privileged["eef_quat"]] for o in obs]),
        "obs/agentview_rgb": np.stack([o.images["agentview"] for o in obs]),
        "obs/eye_in_hand_rgb": np.stack([o.images["wrist"] for o in obs]),
        "obs/ee_pos": state[:, :3],
        "obs/ee_ori": state[:, 3:6],
        "obs/ee_states": state[:, :6],
        "obs/gripper_states": state[:, 6:8],
        "obs/joint_states": np.stack([o.privileged["joint_pos"] for o in obs]),
    }
    out["reasoning"] = [json.dumps(lab) for lab in labels]
    out["problem_info"] = json.dumps({"problem_name": type(raw).__name__, "language_instruction": obs[0].instruction})
    return out


def _write(f: Any, result: dict[str, Any], image_size: int) -> str:
    h5py = _h5py()
    data = f.require_group("data")
    i = int(data.attrs.get("total_demos", 0))
    g = data.create_group(f"demo_{i}")
    for key, arr in result["arrays"].items():
        kw = {"compression": "gzip", "compression_opts": 4} if key.endswith("_rgb") else {}
        g.create_dataset(key, data=arr, **kw)
    g.create_dataset("reasoning", data=np.array(result["reasoning"], dtype=object), dtype=h5py.string_dtype())
    g.attrs.update(num_samples=len(result["arrays"]["actions"]), attempt=result["attempt"], seed=result["seed"], init="random",
                   noise=result.get("noise", 0.0), takeover=result.get("takeover", ""),
                   partial=int(bool(result.get("partial"))))
    data.attrs["total_demos"] = i + 1
    data.attrs["total"] = int(data.attrs.get("total", 0)) + len(result["arrays"]["actions"])
    data.attrs["problem_info"] = result["problem_info"]
    data.attrs["env_args"] = json.dumps({"env_name": "libero", "controller": "OSC_POSE", "image_size": image_size})
    data.attrs["etts_upright"] = 1
    f.flush()
    return g.name


def _done_attempts(path: str) -> tuple[int, set[int]]:
    """(demos written, attempts already tried) of an existing file."""
    if not os.path.exists(path):
        return 0, set()
    with _h5py().File(path, "r") as f:
        data = f.get("data")
        if data is None:
            return 0, set()
        tried = {int(v) for v in json.loads(data.attrs.get("attempts_tried", "[]"))}
        return int(data.attrs.get("total_demos", 0)), tried


def collect_demos(
    suite: str,
    tasks: list[int],
    episodes: int,
    out_dir: str,
    workers: int = 2,
    image_size: int = 128,
    seed: int = 0,
    max_attempts: float = 2.0,
    noise: float = 0.0,
    takeover: str = "",
    takeover_steps: int = 80,
    record_steps: int = 0,
    takeover_min: int = 0,
    load_policy: PolicyLoader | None = None,
) -> dict[str, Any]:
    """Writes `episodes` successful expert demos per task (with `record_steps`, partial ones count
    too); resumes files already there.

    `noise` > 0 perturbs the executed actions (DART, see `expert.run_episode`); recorded actions
    are the expert's. `takeover` (a policy checkpoint, loaded by `load_policy`) records the expert's recovery after that
    policy drove for a random number of steps; with `record_steps` only the first steps of each
    recovery are kept, finished or not (see `record_attempt`).
    """
    from tqdm import tqdm

    from etts.envs.libero.env import get_suite
    from etts.envs.libero.vector import EnvVector

    h5py = _h5py()
    os.makedirs(out_dir, exist_ok=True)
    config = LiberoConfig(suite=suite, image_size=image_size, init="random")
    summary: dict[str, Any] = {"suite": suite, "out": out_dir, "tasks": {}}
    with EnvVector(config, workers) as vec:
        for t in tasks:
            name = f"{suite}/{t}"
            path = os.path.join(out_dir, f"{get_suite(suite).get_task(t).name}_demo.hdf5")
            have, tried = _done_attempts(path)
            todo = [a for a in range(int(episodes * max_attempts)) if a not in tried]
            bar = tqdm(total=episodes, initial=min(have, episodes), desc=name, unit="demo")
            with h5py.File(path, "a") as f:
                for chunk in _chunks(todo, max(1, episodes - have), workers):
                    if have >= episodes:
                        break
                    for _, res in vec.map(record_attempt, [(name, a, seed, noise, takeover, takeover_steps, record_steps, takeover_min, load_policy)
                                                            for a in chunk]):
                        tried.add(res["attempt"])
                        if "arrays" in res and have < episodes:
                            _write(f, res, image_size)
                            have += 1
                            bar.update(1)
                        f.require_group("data").attrs["attempts_tried"] = json.dumps(sorted(tried))
                        f.flush()
            bar.close()
            summary["tasks"][name] = {"demos": have, "attempts": len(tried), "file": path}
    return summary


def _chunks(todo: list[int], need: int, workers: int) -> Iterator[list[int]]:
    """Attempt batches sized to what is still needed (at least one per worker)."""
    i = 0
    while i < len(todo):
        n = max(need, workers)
        yield todo[i : i + n]
        i += n


def read_demos(path: str) -> Iterator[Demo]:
    """Yields the demos of a LIBERO-layout HDF5 file (ours or official), images upright."""
    h5py = _h5py()
    with h5py.File(path, "r") as f:
        data = f["data"]
        flip = not bool(data.attrs.get("etts_upright", 0))
        names = sorted(data.keys(), key=lambda k: int(k.split("_")[-1]))
        for name in names:
            g = data[name]
            obs = {k: np.asarray(v) for k, v in g["obs"].items()}
            if flip:
                obs = {k: (v[:, ::-1] if k.endswith("_rgb") else v) for k, v in obs.items()}
            reasoning = [json.loads(s) for s in g["reasoning"].asstr()[()]] if "reasoning" in g else None
            states = np.asarray(g["states"]) if "states" in g else None
            yield Demo(name=name, actions=np.asarray(g["actions"]), obs=obs, states=states, reasoning=reasoning)
