"""Held-out AUROC of a reasoning-verifier folder (default: the shipped one) on a trainer run's
held-out examples, through `etts.train.reasoning_verifier.evaluate`.

Usage: python scripts/eval_reasoning_verifier.py --demos DIR --cache steps128.npz \
           --examples RUN/examples_test.jsonl [--model etts:weights/reasoning_verifier]

For a verifier trained under rewrites (`etts train reasoning-verifier --rewrites ... --test-rewrites
...`), give the trainer's `--test-rewrites` (the held-out instructions are rebuilt from the same
seed). `--plan-grounding DIR` scores through the `plan_grounded` wrapper (S_c times the plan factor
of `etts.verifiers.plan_grounded`); `--model none` with it scores the plan factor alone.
`--consistency MODEL` makes the base the `scene_consistency` verifier over that reasoning-VLA folder
instead of `--model` (with `--plan-grounding`: the plan factor times the scene's judgement of the rest).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from etts.data import verifier_data as D
from etts.data.steps import split_episodes
from etts.train import reasoning_verifier as R
from etts.weights import resolve


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--demos", required=True)
    p.add_argument("--cache", default="")
    p.add_argument("--examples", required=True, help="examples_test.jsonl of the trainer's run folder")
    p.add_argument("--model", default="etts:weights/reasoning_verifier", help="verifier folder (`none`: no base verifier)")
    p.add_argument("--test-rewrites", default="", help="the trainer's --test-rewrites (e.g. libero_goal:eval)")
    p.add_argument("--rewrite-share", type=float, default=R.RVTrainConfig().rewrite_share)
    p.add_argument("--plan-grounding", default="", help="a folder written by `etts train plan-grounding`")
    p.add_argument("--consistency", default="", help="a reasoning-VLA folder for a `scene_consistency` base verifier")
    p.add_argument("--consistency-power", type=float, default=1.0)
    args = p.parse_args()
    torch.set_num_threads(1)
    cfg = R.RVTrainConfig()
    steps = D.load_steps_cached(args.demos, args.cache or None)
    _, test = split_episodes(steps, cfg.held_out, np.random.default_rng(cfg.seed))
    if args.test_rewrites:
        from etts.data.rewrites import rewrite_steps, rewrite_table

        test = rewrite_steps(test, rewrite_table(args.test_rewrites), args.rewrite_share, cfg.seed + 1)
    if args.consistency:
        from etts.verifiers.consistency import SceneConsistencyVerifierConfig

        verifier = SceneConsistencyVerifierConfig(model=args.consistency, power=args.consistency_power).build()
    else:
        verifier = None if args.model == "none" else R.build_verifier(cfg, Path(resolve(args.model)))
    if args.plan_grounding:
        from etts.models.plan_grounding import load_grounding
        from etts.verifiers.plan_grounded import PlanGroundedVerifier, PlanGroundedVerifierConfig

        verifier = PlanGroundedVerifier(PlanGroundedVerifierConfig(model=args.plan_grounding), verifier,
                                        load_grounding(args.plan_grounding, "--plan-grounding"))
    if verifier is None:
        p.error("--model none needs --plan-grounding")
    m = R.evaluate(verifier, test, D.load_examples(args.examples), cfg.history)  # type: ignore[arg-type]
    print(json.dumps({k: m[k] for k in ("auroc", "auroc_policy_samples", "auroc_policy_objects", "auroc_per_negative", "mean_p_yes", "n",
                                        "n_policy_samples", "n_policy_wrong_object")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
