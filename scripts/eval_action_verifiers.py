"""Pair accuracy and best-of-N pick of several action verifiers on every state of a pairs file.

Usage: python scripts/eval_action_verifiers.py --data pairs.npz [--reward-model DIR ...] [--scene MODEL ...]
           [--modes likelihood,distance] [--traces candidate,own] [--best-of 4] [--json out.json]

Each verifier scores every candidate of every state (a policy sample under its own trace; a
candidate drawn around the expert under none). Reported per verifier: the share of graded pairs it
orders right (`pair_accuracy`; ties count half), the same over pairs of two policy samples
(`pair_accuracy_policy`: what E-TTS and RoboMonkey rank), and the normalised RMSE to the expert of
its pick among N random policy samples against a random pick and the best one. Rows:

* `reward_model:DIR`: a `reward_model` checkpoint (agentview image and instruction);
* `scene_action:MODEL:MODE:TRACE`: the `scene_action` verifier over a reasoning-VLA folder (modes
  `likelihood` and `distance`; conditioned on each candidate's trace, `candidate`, or on the
  model's own, `own`: what a model from `etts train scene-action` is scored with); needs a file
  with the whole observation (`wrist`, `states`: written by `etts data action-pairs`);
* `consensus`: minus the distance to the median of the state's policy samples, a reference that
  needs no model (the centre RoboMonkey's Gaussian resamples around).

For the closed-loop states of `etts data action-pairs --suite ...` the whole file is held out from
every model trained on demonstrations.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from etts.data.pairs import PreferenceData
from etts.reasoning.ecot import ECOT
from etts.types import Observation

Scorer = Callable[[int], np.ndarray]


def observation(data: PreferenceData, s: int) -> Observation:
    if data.wrist is None or data.states is None:
        raise SystemExit("this pairs file keeps the agentview image only (no `wrist`, `states`): rebuild it with "
                         "`etts data action-pairs` to score a verifier that reads the whole observation")
    return Observation(images={"agentview": data.images[s], "wrist": data.wrist[s]}, state=data.states[s],
                       instruction=str(data.instructions[s]))


def reward_model(data: PreferenceData, folder: str) -> Scorer:
    from etts.verifiers.reward_net import RewardNet
    from etts.weights import resolve

    net = RewardNet.load(resolve(folder))
    return lambda s: np.asarray(net.score(data.images[s], str(data.instructions[s]), data.candidates[s]), np.float64)


def scene_action(data: PreferenceData, model: str, mode: str, trace: str) -> Scorer:
    from etts.verifiers.consistency import SceneActionVerifierConfig

    verifier = SceneActionVerifierConfig(model=model, mode=mode, trace=trace).build()  # type: ignore[arg-type]

    def score(s: int) -> np.ndarray:
        obs, out = observation(data, s), np.zeros(data.candidates.shape[1])
        texts = data.reasoning[s] if data.reasoning is not None else np.full(len(out), "")
        for text in dict.fromkeys(texts.tolist()):  # one call per trace
            idx = np.flatnonzero(texts == text)
            trace = ECOT.parse(text) if text else None
            out[idx] = verifier.score(obs, obs.instruction, trace, data.candidates[s][idx])
        return out

    return score


def consensus(data: PreferenceData) -> Scorer:
    def score(s: int) -> np.ndarray:
        pol = np.flatnonzero(data.sources[s] == 0) if data.sources is not None else np.arange(data.candidates.shape[1])
        span = np.asarray(data.high, np.float64) - np.asarray(data.low, np.float64)
        centre = np.median(data.candidates[s][pol], axis=0)
        return -np.sqrt((((data.candidates[s] - centre) / span) ** 2).mean(1))

    return score


def evaluate(data: PreferenceData, scorer: Scorer, best_of: int, seed: int) -> dict[str, float]:
    scores = np.stack([scorer(s) for s in range(len(data.images))])
    acc, acc_policy = data.pair_accuracy(scores)
    rng = np.random.default_rng(seed)
    picked, rand, best = [], [], []
    for k in range(len(data.images)):
        pool = np.flatnonzero(data.sources[k] == 0) if data.sources is not None else np.arange(scores.shape[1])
        if len(pool) < best_of:
            continue
        pick = rng.choice(pool, size=best_of, replace=False)
        e = data.errors[k][pick]
        picked.append(e[int(np.argmax(scores[k][pick]))])
        rand.append(e.mean())
        best.append(e.min())
    return {"pair_accuracy": round(acc, 4), "pairs": len(data.pairs),
            "pair_accuracy_policy": round(acc_policy, 4), "policy_pairs": int(data.policy_pairs().sum()),
            f"best_of_{best_of}_error": round(float(np.mean(picked)), 4), "random_error": round(float(np.mean(rand)), 4),
            "best_error": round(float(np.mean(best)), 4)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True)
    p.add_argument("--reward-model", nargs="*", default=[], help="reward_model checkpoint folders")
    p.add_argument("--scene", nargs="*", default=[], help="reasoning-VLA folders for the scene_action verifier")
    p.add_argument("--modes", default="likelihood,distance", help="scene_action modes, comma-separated")
    p.add_argument("--traces", default="candidate", help="scene_action traces (candidate, own), comma-separated")
    p.add_argument("--best-of", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default="", help="also write the rows to this file")
    args = p.parse_args()
    torch.set_num_threads(1)
    data = PreferenceData.load(args.data)
    rows: dict[str, Scorer] = {"consensus": consensus(data)}
    rows |= {f"reward_model:{f}": reward_model(data, f) for f in args.reward_model}
    rows |= {f"scene_action:{m}:{mode}:{trace}": scene_action(data, m, mode, trace) for m in args.scene
             for mode in args.modes.split(",") for trace in args.traces.split(",")}
    out = {}
    for name, scorer in rows.items():
        out[name] = evaluate(data, scorer, args.best_of, args.seed)
        print(json.dumps({"verifier": name, "states": len(data.images), **out[name]}), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
