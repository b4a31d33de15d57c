"""Held-out pair accuracy and best-of-N pick of an action-verifier folder (default: the shipped
one) on the validation split of a pairs file, drawn as `etts train action-verifier` draws it.

Two verifiers are only comparable on the same split: run this on the newer run's pairs for both.

Usage: python scripts/eval_action_verifier.py --data pairs.npz [more.npz ...] [--model etts:weights/action_verifier]
       [--part K]

`--test-rewrites libero_goal:eval` scores with every episode's instruction replaced by one of its
LIBERO-Plus rewrites. Several files are joined as the trainer joins them; `--part K` reports only the held-out samples of
the K-th file (e.g. the closed-loop states of `etts data action-pairs --suite`).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from etts.data.pairs import PreferenceData, load_preferences
from etts.train.action_verifier import TrainConfig, best_of_n, pair_accuracy
from etts.verifiers.reward_net import RewardNet
from etts.weights import resolve


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, nargs="+", help="the pairs .npz file(s) the trainer read")
    p.add_argument("--part", type=int, help="report only the held-out samples of the PART-th --data file (0-based)")
    p.add_argument("--model", default="etts:weights/action_verifier")
    p.add_argument("--seed", type=int, default=TrainConfig.seed, help="the trainer's --seed")
    p.add_argument("--val-fraction", type=float, default=TrainConfig.val_fraction, help="the trainer's --val-fraction")
    p.add_argument("--low", type=float, nargs="+", help="the trainer's --low (demo files only)")
    p.add_argument("--high", type=float, nargs="+", help="the trainer's --high (demo files only)")
    p.add_argument("--candidates", type=int, default=8, help="the trainer's --candidates (demo files only)")
    p.add_argument("--best-of", type=int, nargs="*", default=[4, 8], help="the trainer's --best-of")
    p.add_argument("--test-rewrites", default="",
                   help="SUITE:SPLIT: score under LIBERO-Plus rewrites of each episode's instruction (etts.data.rewrites)")
    args = p.parse_args()
    torch.set_num_threads(1)
    parts = [load_preferences(d, np.random.default_rng(args.seed), args.low, args.high, args.candidates) for d in args.data]
    data = PreferenceData.concat(parts)
    if args.test_rewrites:
        from dataclasses import replace

        from etts.data.rewrites import rewrite_instructions, rewrite_table

        episodes = data.episodes if data.episodes is not None else np.arange(len(data.images))
        data = replace(data, instructions=np.array(rewrite_instructions(
            data.instructions, episodes, rewrite_table(args.test_rewrites), 1.0, args.seed + 1)))
    _, val_idx = data.split(args.val_fraction, np.random.default_rng(args.seed))
    net = RewardNet.load(resolve(args.model))
    val = data.held_out_samples(args.val_fraction, np.random.default_rng(args.seed))
    if args.part is not None:
        if not 0 <= args.part < len(parts):
            p.error(f"--part {args.part}: there are {len(parts)} --data files")
        start = sum(len(q.images) for q in parts[: args.part])
        mine = np.arange(start, start + len(parts[args.part].images))
        val = val[np.isin(val, mine)]
        val_idx = val_idx[np.isin(data.pairs[val_idx, 0], mine)]
    print(json.dumps({"model": args.model, "val_pairs": len(val_idx), "pair_accuracy": pair_accuracy(net, data, val_idx),
                      "best_of_n": best_of_n(net, data, val, tuple(args.best_of), seed=args.seed)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
