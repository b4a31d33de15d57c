"""Held-out pair accuracy and best-of-N pick of an action-verifier folder (default: the shipped
one) on the validation split of a pairs file, drawn as `etts train action-verifier` draws it.

Two verifiers are only comparable on the same split: run this on the newer run's pairs for both.

Usage: python scripts/eval_action_verifier.py --data pairs.npz [--model etts:weights/action_verifier]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from etts.train.action_verifier import TrainConfig, best_of_n, pair_accuracy
from etts.train.pairs import load_preferences
from etts.verifiers.reward_net import RewardNet
from etts.weights import resolve


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="the pairs .npz the trainer read (etts data action-pairs)")
    p.add_argument("--model", default="etts:weights/action_verifier")
    p.add_argument("--seed", type=int, default=TrainConfig.seed, help="the trainer's --seed")
    p.add_argument("--val-fraction", type=float, default=TrainConfig.val_fraction, help="the trainer's --val-fraction")
    p.add_argument("--low", type=float, nargs="+", help="the trainer's --low (demo files only)")
    p.add_argument("--high", type=float, nargs="+", help="the trainer's --high (demo files only)")
    p.add_argument("--candidates", type=int, default=8, help="the trainer's --candidates (demo files only)")
    p.add_argument("--best-of", type=int, nargs="*", default=[4, 8], help="the trainer's --best-of")
    args = p.parse_args()
    torch.set_num_threads(1)
    data = load_preferences(args.data, np.random.default_rng(args.seed), args.low, args.high, args.candidates)
    _, val_idx = data.split(args.val_fraction, np.random.default_rng(args.seed))
    net = RewardNet.load(resolve(args.model))
    val = data.held_out_samples(args.val_fraction, np.random.default_rng(args.seed))
    print(json.dumps({"model": args.model, "val_pairs": len(val_idx), "pair_accuracy": pair_accuracy(net, data, val_idx),
                      "best_of_n": best_of_n(net, data, val, tuple(args.best_of), seed=args.seed)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
