"""Is a policy's failure a choice among its own samples? Its plan distribution, canonical vs perturbed.

For every task of a LIBERO suite and a perturbed copy of it (e.g. `libero_goal` and LIBERO-PRO's
paraphrased `libero_goal_lan`), the embedded policy's reasoning head samples N plans at the first
observation of K init states; a plan is right when it is the plan the policy gives greedily for the
canonical instruction of the same task and scene (its training distribution). Printed per task:
the share of right plans among the samples and whether the greedy plan is right, for both suites,
then one JSON line. A perturbation that moves the greedy plan off while the samples still hold the
right plan is what selection can fix; one that leaves no right sample is not.

    python benchmarks/plan_choice.py --checkpoint DIR/model --suite libero_goal --perturbed libero_goal_lan \
        --tasks 1,2,4,6,8,9 --states 40,41,42 --samples 64
"""

from __future__ import annotations

import argparse
import json
from collections import Counter

import numpy as np


def plans(policy, obs, n: int, temperature: float, seed: int) -> list[str]:
    """n sampled plans (temperature > 0) or the greedy plan (temperature 0) at this observation."""
    from etts.types import Prompt

    policy.config.reasoning_temperature = temperature
    out = policy.sample_reasoning(obs, Prompt(instruction=obs.instruction), n, np.random.default_rng(seed))
    return [r.fields["plan"] for r in out]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--suite", default="libero_goal")
    p.add_argument("--perturbed", default="libero_goal_lan")
    p.add_argument("--tasks", default="1,2,4,6,8,9")
    p.add_argument("--states", default="40,41,42")
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    import etts.envs.libero  # noqa: F401  (registers the env)
    from etts.policies.embedded import EmbeddedECoTConfig
    from etts.registry import ENVS

    policy = EmbeddedECoTConfig(checkpoint=args.checkpoint).build()
    envs = {s: ENVS.get("libero")(suite=s, image_size=128, init="bundled").build() for s in (args.suite, args.perturbed)}
    rows, total = [], Counter()
    for t in (int(x) for x in args.tasks.split(",")):
        row: dict = {"task": t}
        for k, s in enumerate(envs):
            right = samples = greedy_right = 0
            for e in (int(x) for x in args.states.split(",")):
                obs = envs[s].reset(f"{s}/{t}", e, args.seed)
                if k == 0:
                    truth = plans(policy, obs, 1, 0.0, args.seed)[0]
                    row.setdefault("truth", {})[e] = truth
                truth = row["truth"][e]
                got = plans(policy, obs, args.samples, 1.0, args.seed + e)
                right += sum(g == truth for g in got)
                samples += len(got)
                greedy_right += plans(policy, obs, 1, 0.0, args.seed)[0] == truth
            n_states = len(row["truth"])
            row[s] = {"instruction": obs.instruction, "sampled_right": right / samples,
                      "greedy_right": greedy_right / n_states}
            total[f"{s}:sampled"] += right / samples
            total[f"{s}:greedy"] += greedy_right / n_states
        rows.append(row)
        print(f"task {t}: " + "  |  ".join(
            f"{s} {row[s]['instruction']!r}: sampled right {row[s]['sampled_right']:.2f}, greedy right "
            f"{row[s]['greedy_right']:.2f}" for s in envs))
    for env in envs.values():
        env.close()
    n = len(rows)
    summary = {k: round(v / n, 3) for k, v in total.items()}
    print(json.dumps({"tasks": [r["task"] for r in rows], "mean": summary,
                      "rows": [{k: v for k, v in r.items() if k != "truth"} for r in rows]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
