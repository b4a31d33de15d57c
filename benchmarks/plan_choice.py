"""Is a policy's failure a choice among its own samples? Its plans under perturbed instructions.

For every selected task of a perturbed LIBERO suite (LIBERO-PRO's paraphrased `libero_goal_lan`, or
LIBERO-Plus's `language` category), the embedded policy's reasoning head samples N plans at the
first observation; a plan is right when it is the plan the policy gives greedily, at the same
observation, for the canonical instruction of the task it perturbs (its training distribution).
Printed: per task the share of right plans among the samples and whether the greedy plan is right,
then the means per canonical task (and per LIBERO-Plus level), and one JSON line last. A perturbation
that moves the greedy plan off while the samples still hold the right plan is what selection among
samples can fix; one that leaves no right sample is not.

    python benchmarks/plan_choice.py --checkpoint DIR/model --env libero --suite libero_goal_lan --tasks 1,2,4,6,8,9
    python benchmarks/plan_choice.py --checkpoint DIR/model --env libero_plus --suite libero_goal --category language \
        --tasks 1,2,4,6,8,9 --per-task 8
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from typing import Any

import numpy as np


def plans(policy: Any, obs: Any, instruction: str, n: int, temperature: float, seed: int) -> list[str]:
    """n sampled plans (temperature > 0) or the greedy plan (temperature 0) for `instruction` at `obs`."""
    from etts.types import Prompt

    policy.config.reasoning_temperature = temperature
    out = policy.sample_reasoning(obs, Prompt(instruction=instruction), n, np.random.default_rng(seed))
    return [r.fields["plan"] for r in out]


def canonical(suite: str) -> dict[str, tuple[int, str]]:
    """BDDL stem of each task of a canonical suite -> (index, instruction)."""
    from etts.envs.libero.env import get_suite

    s = get_suite(suite)
    return {s.get_task(i).name: (i, s.get_task(i).language) for i in range(s.n_tasks)}


def base_of(args: argparse.Namespace, spec: Any) -> str:
    if args.env == "libero_plus":
        return str(spec.info["base"])
    from etts.envs.libero.env import get_suite, parse_task

    suite, idx = parse_task(spec.name)
    return str(get_suite(suite).get_task(idx).name)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--env", default="libero", choices=["libero", "libero_plus"])
    p.add_argument("--suite", default="libero_goal_lan")
    p.add_argument("--category", default="language", help="libero_plus only")
    p.add_argument("--canonical", default="libero_goal")
    p.add_argument("--tasks", default="1,2,4,6,8,9", help="indices of the canonical tasks whose perturbations to read")
    p.add_argument("--per-task", type=int, default=0, help="at most this many perturbed tasks per canonical task (0: all)")
    p.add_argument("--states", default="0", help="init states (episodes) of each perturbed task")
    p.add_argument("--samples", type=int, default=32)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    import etts.envs.libero  # registers the envs
    from etts.policies.embedded import EmbeddedECoTConfig
    from etts.registry import ENVS

    if args.env == "libero_plus":
        import etts.envs.libero.plus  # noqa: F401
        env_cfg = ENVS.get("libero_plus")(suite=args.suite, category=args.category, image_size=128)
    else:
        env_cfg = ENVS.get("libero")(suite=args.suite, image_size=128, init="bundled")
    env = env_cfg.build()
    policy = EmbeddedECoTConfig(checkpoint=args.checkpoint).build()
    canon = canonical(args.canonical)
    wanted = {int(x) for x in args.tasks.split(",")}
    taken: dict[int, int] = defaultdict(int)
    rows = []
    for spec in env.tasks():
        idx, text = canon.get(base_of(args, spec), (-1, ""))
        if idx not in wanted or (args.per_task and taken[idx] >= args.per_task):
            continue
        taken[idx] += 1
        for e in (int(x) for x in args.states.split(",")):
            obs = env.reset(spec.name, e, args.seed)
            truth = plans(policy, obs, text, 1, 0.0, args.seed)[0]
            got = plans(policy, obs, obs.instruction, args.samples, 1.0, args.seed + e)
            row = {"task": spec.name, "canonical": idx, "episode": e, "instruction": obs.instruction,
                   "level": (spec.info or {}).get("level"),
                   "sampled_right": sum(g == truth for g in got) / len(got),
                   "greedy_right": float(plans(policy, obs, obs.instruction, 1, 0.0, args.seed)[0] == truth)}
            rows.append(row)
            print(f"{spec.name} (canonical {idx}, level {row['level']}) {obs.instruction!r}: "
                  f"sampled right {row['sampled_right']:.2f}, greedy right {row['greedy_right']:.0f}")
    env.close()

    def means(key: str) -> dict[str, dict[str, float]]:
        groups: dict[Any, list[dict[str, Any]]] = defaultdict(list)
        for r in rows:
            groups[r[key]].append(r)
        return {str(k): {"n": len(v), "sampled_right": round(float(np.mean([r["sampled_right"] for r in v])), 3),
                         "greedy_right": round(float(np.mean([r["greedy_right"] for r in v])), 3),
                         "no_right_sample": round(float(np.mean([r["sampled_right"] == 0 for r in v])), 3)}
                for k, v in sorted(groups.items(), key=lambda kv: str(kv[0]))}

    summary = {"by_canonical_task": means("canonical"), "by_level": means("level"),
               "all": {"n": len(rows), "sampled_right": round(float(np.mean([r["sampled_right"] for r in rows])), 3),
                       "greedy_right": round(float(np.mean([r["greedy_right"] for r in rows])), 3)}}
    for k, v in summary["by_canonical_task"].items():
        print(f"canonical task {k}: {v}")
    for k, v in summary["by_level"].items():
        print(f"level {k}: {v}")
    print(json.dumps({"args": vars(args), **summary}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
