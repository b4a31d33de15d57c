"""Held-out critique accuracy of a feedback-advisor folder (default: the shipped one) on the
rejected traces of a trainer run's held-out examples, through `etts.train.feedback.evaluate`
(the same requests `etts train feedback` reports on), so two advisors compare on one set.

Usage: python scripts/eval_feedback_advisor.py --demos DIR --cache steps128.npz \
           --examples RUN/examples_test.jsonl [--model etts:weights/feedback_advisor] [--n 40]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from etts.data import verifier_data as D
from etts.data.steps import split_episodes
from etts.train import feedback as F
from etts.weights import resolve


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--demos", required=True)
    p.add_argument("--cache", default="")
    p.add_argument("--examples", required=True, help="examples_test.jsonl of the trainer's run folder")
    p.add_argument("--model", default="etts:weights/feedback_advisor")
    p.add_argument("--n", type=int, default=F.FBTrainConfig().eval_examples, help="requests (the trainer reports on 40)")
    args = p.parse_args()
    torch.set_num_threads(1)
    cfg = F.FBTrainConfig()
    steps = D.load_steps_cached(args.demos, args.cache or None)
    _, test = split_episodes(steps, F.RVTrainConfig().held_out, np.random.default_rng(cfg.seed))
    reqs = F.held_out_requests(test, D.load_examples(args.examples), cfg.seed, args.n)
    advisor = F.advisor_config(cfg, resolve(args.model)).build()
    m = F.evaluate(advisor, test, reqs)
    print(json.dumps({k: m[k] for k in ("exact", "subtask", "move", "n")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
