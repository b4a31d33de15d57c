"""Preference data for the action verifier from a policy's own samples at demonstration states.

    etts data action-pairs --demos $DATA/demos/clean_t01 --policy etts:weights/policy --out pairs.npz

At `--steps-per-episode` states of every demo episode the policy sees what it sees in the
simulator (agentview + wrist image, proprio, instruction), samples reasoning traces and
actions under each of them (`--samples` in all), and a few candidates are drawn around the
expert action (`--expert-samples`) so low errors are covered too. Each candidate is graded
by its normalised RMSE to the expert action (`etts.data.pairs.normalized_rmse`) and graded
(winner, loser) pairs are formed. The file is a `PreferenceData` with `episodes`, `sources`
(0: policy, 1: around the expert) and `reasoning` (the trace text of each policy sample), so
`etts train action-verifier --data FILE` holds out whole episodes and reports best-of-N.
The observation (agentview and wrist images, proprio) and the instruction are stored as verifier
input; the reward model reads the agentview image and the instruction.

With `--suite` instead of `--demos` the states are the policy's own, in closed loop:

    etts data action-pairs --suite libero_object --tasks 0,1 --episodes 10 --policy etts:weights/policy --out pairs.npz

The policy drives (one sampled trace and action per step, as the `base` arm does) from random
init states, and every `--every` steps the candidates are graded against what the LIBERO expert
would do from that state (`etts.envs.libero.labels.expert_now`, privileged state used only as the
label). These are the states a verifier meets at test time, where a stuck or drifting policy most
needs a good pick; demonstration states never show them.
"""

from __future__ import annotations

import itertools
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from etts.config import knob
from etts.data.pairs import PreferenceData, candidates_around, make_pairs, normalized_rmse
from etts.data.steps import Steps, step_observation
from etts.train.command import parse_command, save_config
from etts.types import Observation, Prompt

POLICY, EXPERT = 0, 1


def pick_states(episode: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """`k` step indices per episode (all when shorter), spread over it: one random step per stratum."""
    out = []
    for e in np.unique(episode):
        idx = np.flatnonzero(episode == e)
        if len(idx) <= k:
            out.append(idx)
            continue
        edges = np.linspace(0, len(idx), k + 1).astype(int)
        out.append(idx[[rng.integers(lo, hi) for lo, hi in itertools.pairwise(edges)]])
    return np.concatenate(out)


def policy_samples(policy: Any, obs: Observation, n: int, per_trace: int, rng: np.random.Generator
                   ) -> tuple[np.ndarray, list[str]]:
    """`n` actions (n, D): `per_trace` under each of ceil(n / per_trace) sampled reasoning traces."""
    prompt = Prompt(obs.instruction)
    traces = policy.sample_reasoning(obs, prompt, -(-n // per_trace), rng)
    actions, texts = [], []
    for trace in traces:
        actions.append(policy.sample_actions(obs, prompt, trace, per_trace, rng))
        texts += [trace.text] * per_trace
    return np.concatenate(actions)[:n], texts[:n]


def _sources(samples: int, expert_samples: int, states: int) -> np.ndarray:
    """(states, samples + expert_samples): each state's policy samples, then its near-expert candidates."""
    return np.tile(np.r_[np.full(samples, POLICY), np.full(expert_samples, EXPERT)], (states, 1))


def build_action_pairs(
    steps: Steps, policy: Any, rng: np.random.Generator, steps_per_episode: int = 16, samples: int = 12,
    expert_samples: int = 4, per_trace: int = 2, low: np.ndarray | None = None, high: np.ndarray | None = None,
    min_gap: float = 0.01, max_pairs: int = 32, progress: bool = False,
) -> PreferenceData:
    """Policy and near-expert candidates at sampled demo states, graded by normalised RMSE."""
    dim = steps.actions.shape[1]
    low = -np.ones(dim) if low is None else np.asarray(low, np.float64)
    high = np.ones(dim) if high is None else np.asarray(high, np.float64)
    states = pick_states(steps.episode, steps_per_episode, rng)
    cands, errs, texts, pairs = [], [], [], []
    for s, i in enumerate(tqdm(states, desc="action pairs", unit="state", disable=not progress)):
        if hasattr(policy, "reset"):
            policy.reset()
        c, e, why, p = grade_state(policy, step_observation(steps, int(i)), steps.actions[i].astype(np.float64), rng,
                                   samples, expert_samples, per_trace, low, high, min_gap, max_pairs)
        cands.append(c)
        errs.append(e)
        texts.append(why)
        pairs.append(np.concatenate([np.full((len(p), 1), s), p], axis=1))
    return PreferenceData(
        images=steps.agentview[states], instructions=np.asarray([steps.instructions[i] for i in states], dtype=str),
        experts=steps.actions[states].astype(np.float64), candidates=np.stack(cands), errors=np.stack(errs),
        pairs=np.concatenate(pairs).astype(np.int64), low=low, high=high, episodes=steps.episode[states].astype(np.int64),
        sources=_sources(samples, expert_samples, len(states)),
        reasoning=np.asarray(texts, dtype=str), wrist=steps.wrist[states],
        states=steps.state[states, :8].astype(np.float32),
    )


def grade_state(
    policy: Any, obs: Observation, expert: np.ndarray, rng: np.random.Generator, samples: int, expert_samples: int,
    per_trace: int, low: np.ndarray, high: np.ndarray, min_gap: float, max_pairs: int,
) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray]:
    """Policy and near-expert candidates at one state: (candidates, errors, trace texts, pairs)."""
    acts, why = policy_samples(policy, obs, samples, per_trace, rng)
    c = np.concatenate([np.clip(acts, low, high), candidates_around(expert, expert_samples, rng, low, high)])
    e = normalized_rmse(c, expert, low, high)
    return c, e, why + [""] * expert_samples, make_pairs(e, rng, min_gap, max_pairs)


def rollout_action_pairs(
    env: Any, policy: Any, tasks: list[str], episodes: int, seed: int, rng: np.random.Generator, every: int = 3,
    samples: int = 12, expert_samples: int = 4, per_trace: int = 2, min_gap: float = 0.002, max_pairs: int = 48,
    camera: str = "agentview", progress: bool = False,
) -> tuple[PreferenceData, dict[str, Any]]:
    """Graded candidates at the states the policy visits in closed loop (labels: `expert_now`).

    `env` must reset to init states no evaluation uses (`init: random`). Episode ids in the data
    are `task index * 10000 + episode` (the index in the suite, from `<suite>/<index>`), so a held-out
    split keeps whole episodes apart.
    """
    from etts.envs.libero.labels import expert_now

    dim = int(getattr(policy, "action_dim", 7))
    low, high = -np.ones(dim), np.ones(dim)
    images: list[np.ndarray] = []
    experts: list[np.ndarray] = []
    cands: list[np.ndarray] = []
    errs: list[np.ndarray] = []
    pairs: list[np.ndarray] = []
    instructions: list[str] = []
    texts: list[list[str]] = []
    eps: list[int] = []
    wrists: list[np.ndarray] = []
    states: list[np.ndarray] = []
    stats = {"episodes": 0, "successes": 0, "steps": 0}
    bar = tqdm(total=len(tasks) * episodes, desc="rollouts", unit="episode", disable=not progress)
    for ti, task in enumerate(tasks):
        tid = int(task.rsplit("/", 1)[1]) if task.rsplit("/", 1)[-1].isdigit() else ti  # the suite's task index
        for ep in range(episodes):
            if hasattr(policy, "reset"):
                policy.reset()
            obs = env.reset(task, ep, seed)
            t = 0
            while True:
                prompt = Prompt(obs.instruction)
                if t % every == 0:
                    want = np.asarray(expert_now(obs)["action"], np.float64)
                    c, e, why, p = grade_state(policy, obs, want, rng, samples, expert_samples, per_trace, low, high,
                                               min_gap, max_pairs)
                    s = len(images)
                    images.append(obs.images[camera])
                    wrists.append(obs.images["wrist"])
                    states.append(np.asarray(obs.state, np.float32)[:8])
                    instructions.append(obs.instruction)
                    experts.append(want)
                    cands.append(c)
                    errs.append(e)
                    texts.append(why)
                    pairs.append(np.concatenate([np.full((len(p), 1), s), p], axis=1))
                    eps.append(tid * 10000 + ep)
                    action = c[0]  # the first trace's first action: a `base` sample
                else:
                    trace = policy.sample_reasoning(obs, prompt, 1, rng)[0]
                    action = policy.sample_actions(obs, prompt, trace, 1, rng)[0]
                result = env.step(np.asarray(action, np.float64))
                obs, t = result.observation, t + 1
                if result.done:
                    break
            stats["episodes"] += 1
            stats["successes"] += int(bool(result.success))
            stats["steps"] += t
            bar.update(1)
    bar.close()
    data = PreferenceData(
        images=np.stack(images), instructions=np.asarray(instructions, dtype=str), experts=np.stack(experts),
        candidates=np.stack(cands), errors=np.stack(errs), pairs=np.concatenate(pairs).astype(np.int64), low=low,
        high=high, episodes=np.asarray(eps, np.int64),
        sources=_sources(samples, expert_samples, len(images)),
        reasoning=np.asarray(texts, dtype=str), wrist=np.stack(wrists), states=np.stack(states),
    )
    return data, stats


@dataclass
class ActionPairsConfig:
    """`etts data action-pairs` (flags, `--config FILE.yaml` or `--set`; saved as `<out stem>.config.yaml`)."""

    demos: str = knob("", doc="HDF5 demo file or folder (etts data demos): the demos' states")
    suite: str = knob("", doc="LIBERO suite (libero_object, libero_spatial; libero_goal's pick-and-place tasks): the "
                      "policy's own states in closed loop")
    tasks: str = knob("", doc="with suite: comma-separated task indices (default: all)")
    episodes: int = knob(10, doc="with suite: episodes per task (random init states)")
    every: int = knob(3, doc="with suite: grade every k-th step")
    policy: str = knob("", doc="embedded policy checkpoint (<etts train policy --out>/model)")
    out: str = knob("", doc="preference .npz to write")
    steps_per_episode: int = knob(16, ge=1)
    samples: int = knob(12, ge=1, doc="policy samples per state")
    expert_samples: int = knob(4, ge=0, doc="candidates around the expert per state")
    per_trace: int = knob(2, ge=1, doc="actions per sampled reasoning trace")
    temperature: float = knob(1.0, ge=0, doc="reasoning and action temperature")
    image_size: int = knob(128, ge=8, doc="stored agentview size (policy input is resized)")
    max_demos: int | None = knob(None, ge=1, doc="demos per file")
    max_pairs: int = knob(48, ge=1, doc="pairs per state")
    min_gap: float = knob(0.002, ge=0, doc="least error gap of a pair (policy samples are close)")
    seed: int = 0


def main(argv: list[str]) -> int:
    """`etts data action-pairs`."""
    args = parse_command("etts data action-pairs", (__doc__ or "").split("\n")[0], ActionPairsConfig, argv,
                         required=("policy", "out"))
    if bool(args.demos) == bool(args.suite):
        print("etts data action-pairs: error: give one of --demos (the demos' states) or --suite (the policy's own "
              "states in closed loop)", file=sys.stderr)
        return 2
    from etts.data.steps import load_steps
    from etts.policies.embedded import EmbeddedECoTConfig

    t0 = time.perf_counter()
    policy = EmbeddedECoTConfig(checkpoint=args.policy, reasoning_temperature=args.temperature,
                                action_temperature=args.temperature).build()
    if args.suite:
        return _rollouts(args, policy, t0)
    steps = load_steps(args.demos, image_size=args.image_size, max_demos=args.max_demos)
    data = build_action_pairs(steps, policy, np.random.default_rng(args.seed), args.steps_per_episode, args.samples,
                              args.expert_samples, args.per_trace, min_gap=args.min_gap, max_pairs=args.max_pairs,
                              progress=True)
    data.save(args.out)
    save_config(args, Path(args.out).parent, Path(args.out).stem + ".config.yaml")
    pol = data.errors[:, : args.samples]
    print(json.dumps({"out": args.out, "states": len(data.images), "episodes": len(np.unique(np.asarray(data.episodes))),
                      "pairs": len(data.pairs), "policy_error_mean": round(float(pol.mean()), 4),
                      "policy_error_min_mean": round(float(pol.min(1).mean()), 4),
                      "expert_noise_error_mean": round(float(data.errors[:, args.samples :].mean()), 4),
                      "seconds": round(time.perf_counter() - t0, 1)}))
    return 0


def _rollouts(args: ActionPairsConfig, policy: Any, t0: float) -> int:
    from etts.envs.libero import LiberoConfig

    if not args.suite.startswith(("libero_object", "libero_spatial", "libero_goal")):
        raise SystemExit(f"--suite {args.suite}: closed-loop labels (expert_now) need tasks of one pick-and-place: "
                         "libero_object, libero_spatial (and their LIBERO-PRO variants) or libero_goal's")
    if args.every < 1 or args.episodes < 1:
        raise SystemExit(f"--every and --episodes must be at least 1 (got {args.every} and {args.episodes})")
    try:
        wanted = [int(t) for t in args.tasks.split(",") if t.strip()] if args.tasks else None
    except ValueError:
        raise SystemExit(f"--tasks {args.tasks!r}: comma-separated task indices, e.g. 0,1,2") from None
    env = LiberoConfig(suite=args.suite, image_size=args.image_size, init="random").build()
    try:
        names = env.tasks()
        idx = wanted if wanted is not None else list(range(len(names)))
        bad = [i for i in idx if not 0 <= i < len(names)]
        if bad:
            raise SystemExit(f"--tasks {bad}: {args.suite} has tasks 0-{len(names) - 1}")
        try:
            data, stats = rollout_action_pairs(
                env, policy, [names[i].name for i in idx], args.episodes, args.seed, np.random.default_rng(args.seed),
                args.every, args.samples, args.expert_samples, args.per_trace, args.min_gap, args.max_pairs, progress=True)
        except ValueError as e:  # expert_now: a task that is not one pick-and-place
            raise SystemExit(f"--tasks: {e}") from None
    finally:
        env.close()
    data.save(args.out)
    save_config(args, Path(args.out).parent, Path(args.out).stem + ".config.yaml")
    pol = data.errors[:, : args.samples]
    print(json.dumps({"out": args.out, "states": len(data.images), **stats, "pairs": len(data.pairs),
                      "policy_error_mean": round(float(pol.mean()), 4),
                      "policy_error_min_mean": round(float(pol.min(1).mean()), 4),
                      "seconds": round(time.perf_counter() - t0, 1)}))
    return 0
