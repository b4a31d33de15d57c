"""`etts eval verifier|advisor|action-verifier|action-verifiers|calibration`: a trained module scored on
held-out data, drawn as its trainer draws it, so that two folders compare on one set.

    etts eval verifier --demos DIR --cache steps128.npz --examples RUN/examples_test.jsonl [--model FOLDER]
    etts eval advisor --demos DIR --cache steps128.npz --examples RUN/examples_test.jsonl [--model FOLDER]
    etts eval action-verifier --data pairs.npz [more.npz ...] [--model FOLDER] [--part K]
    etts eval action-verifiers --data pairs.npz [--reward-model DIR ...] [--scene MODEL ...]
    etts eval calibration calibration.json [more.json ...]

Each is one config dataclass on the command line (`etts.train.command`: a flag per setting,
`--config FILE.yaml`, `--set key=value`). The first four print JSON; `calibration` a Markdown table.

* `verifier`: the held-out AUROC of a reasoning-verifier folder on a trainer run's held-out examples
  (`etts.train.reasoning_verifier.evaluate`). For a verifier trained under rewrites give the trainer's
  `--test-rewrites` (the held-out instructions are rebuilt from the same seed). `--plan-grounding DIR`
  scores through the `plan_grounded` wrapper (S_c times the plan factor); `--model none` with it
  scores the plan factor alone. `--consistency MODEL` makes the base the `scene_consistency` verifier
  over that reasoning-VLA folder instead of `--model`.
* `advisor`: the held-out critique accuracy of a feedback-advisor folder on the rejected traces of a
  trainer run's held-out examples (`etts.train.feedback.evaluate`, the requests `etts train feedback`
  reports on). For an advisor trained with plan critiques give `--test-rewrites` and
  `--plan-critique`; `--plan-only` scores only the requests whose critique should state the plan.
* `action-verifier`: the held-out pair accuracy and best-of-N pick of an action-verifier folder on
  the validation split of a pairs file, drawn as `etts train action-verifier` draws it (two
  verifiers compare only on the same split: run it on the newer run's pairs for both). Several
  files are joined as the trainer joins them; `--part K` reports only the held-out samples of the
  K-th; `--test-rewrites SUITE:SPLIT` scores with each episode's instruction replaced by one of its
  LIBERO-Plus rewrites.
* `action-verifiers`: several action verifiers on every state of a pairs file. Per verifier: the
  share of graded pairs it orders right (`pair_accuracy`; ties count half), the same over pairs of
  two policy samples (`pair_accuracy_policy`: what E-TTS and RoboMonkey rank), and the normalised
  RMSE to the expert of its pick among N random policy samples against a random pick and the best
  one. Rows: `reward_model:DIR` (a `reward_model` checkpoint), `scene_action:MODEL:MODE:TRACE` (the
  `scene_action` verifier over a reasoning-VLA folder, modes `likelihood` and `distance`, conditioned
  on each candidate's trace, `candidate`, or on the model's own, `own`; needs a file with the whole
  observation, `wrist` and `states`, as `etts data action-pairs` writes), and `consensus` (minus the
  distance to the median of the state's policy samples: the centre RoboMonkey resamples around).
* `calibration`: a Markdown table of action-verifier calibrations (`calibration.json` files written
  by `etts train calibrate-action-verifier`): the fit, its held-out metrics and the Ŝ_a it gives.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from etts.config import knob
from etts.train.command import parse_command


def _threads() -> None:
    import torch

    torch.set_num_threads(1)


def _held_out_steps(demos: str, cache: str, held_out: float, seed: int, test_rewrites: str, rewrite_share: float) -> Any:
    """The trainers' held-out demo episodes, their instructions rewritten as the trainer rewrote them."""
    from etts.data import verifier_data as D
    from etts.data.steps import split_episodes

    steps = D.load_steps_cached(demos, cache or None)
    _, test = split_episodes(steps, held_out, np.random.default_rng(seed))
    if test_rewrites:
        from etts.data.rewrites import rewrite_steps, rewrite_table

        test = rewrite_steps(test, rewrite_table(test_rewrites), rewrite_share, seed + 1)
    return test


@dataclass
class VerifierEvalConfig:
    demos: str = knob("", doc="the demo folder the trainer read")
    cache: str = knob("", doc="the trainer's step cache (.npz)")
    examples: str = knob("", doc="examples_test.jsonl of the trainer's run folder")
    model: str = knob("etts:weights/reasoning_verifier", doc="verifier folder (`none`: no base verifier)")
    test_rewrites: str = knob("", doc="the trainer's --test-rewrites (e.g. libero_goal:eval)")
    rewrite_share: float = knob(0.8, ge=0.0, le=1.0, doc="the trainer's --rewrite-share")
    plan_grounding: str = knob("", doc="a folder written by `etts train plan-grounding`")
    consistency: str = knob("", doc="a reasoning-VLA folder for a `scene_consistency` base verifier")
    consistency_power: float = knob(1.0, gt=0.0, doc="the scene_consistency verifier's power")


def verifier_main(argv: list[str]) -> int:
    """`etts eval verifier`."""
    prog = "etts eval verifier"
    args = parse_command(prog, "held-out AUROC of a reasoning verifier on a trainer run's held-out examples",
                         VerifierEvalConfig, argv, required=("demos", "examples"))
    from etts.data import verifier_data as D
    from etts.train import reasoning_verifier as R
    from etts.weights import resolve

    if args.model == "none" and not args.plan_grounding and not args.consistency:
        raise SystemExit(f"{prog}: error: --model none needs --plan-grounding")
    _threads()
    cfg = R.RVTrainConfig()
    test = _held_out_steps(args.demos, args.cache, cfg.held_out, cfg.seed, args.test_rewrites, args.rewrite_share)
    verifier: Any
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
    m = R.evaluate(verifier, test, D.load_examples(args.examples), cfg.history)
    print(json.dumps({k: m[k] for k in ("auroc", "auroc_policy_samples", "auroc_policy_objects", "auroc_per_negative",
                                        "mean_p_yes", "n", "n_policy_samples", "n_policy_wrong_object")}))
    return 0


@dataclass
class AdvisorEvalConfig:
    demos: str = knob("", doc="the demo folder the trainer read")
    cache: str = knob("", doc="the trainer's step cache (.npz)")
    examples: str = knob("", doc="examples_test.jsonl of the trainer's run folder")
    model: str = knob("etts:weights/feedback_advisor", doc="advisor folder")
    n: int = knob(40, ge=1, doc="requests (the trainer reports on 40)")
    test_rewrites: str = knob("", doc="the trainer's --test-rewrites (e.g. libero_goal:eval)")
    rewrite_share: float = knob(0.8, ge=0.0, le=1.0, doc="the trainer's --rewrite-share")
    plan_critique: bool = knob(False, doc="wanted critiques state the plan (as trained)")
    plan_only: bool = knob(False, doc="only requests whose critique should state the plan")
    max_new_tokens: int = knob(64, ge=1, doc="tokens per critique")


def advisor_main(argv: list[str]) -> int:
    """`etts eval advisor`."""
    args = parse_command("etts eval advisor", "held-out critique accuracy of a feedback advisor",
                         AdvisorEvalConfig, argv, required=("demos", "examples"))
    from etts.data import verifier_data as D
    from etts.train import feedback as F
    from etts.weights import resolve

    _threads()
    cfg = F.FBTrainConfig(max_new_tokens=args.max_new_tokens)
    test = _held_out_steps(args.demos, args.cache, F.RVTrainConfig().held_out, cfg.seed, args.test_rewrites,
                           args.rewrite_share)
    reqs = F.held_out_requests(test, D.load_examples(args.examples), cfg.seed, args.n, args.plan_critique, args.plan_only)
    advisor = F.advisor_config(cfg, resolve(args.model)).build()
    m = F.evaluate(advisor, test, reqs)
    print(json.dumps({k: m[k] for k in ("exact", "subtask", "move", "plan", "n") if k in m}))
    return 0


@dataclass
class ActionVerifierEvalConfig:
    data: list[str] = field(default_factory=list, metadata={"doc": "the pairs .npz file(s) the trainer read"})
    part: int | None = knob(None, ge=0, doc="report only the held-out samples of the PART-th --data file (0-based)")
    model: str = knob("etts:weights/action_verifier", doc="action-verifier folder")
    seed: int = knob(0, doc="the trainer's --seed")
    val_fraction: float = knob(0.2, gt=0.0, le=1.0, doc="the trainer's --val-fraction")
    low: list[float] | None = field(default=None, metadata={"doc": "the trainer's --low (demo files only)"})
    high: list[float] | None = field(default=None, metadata={"doc": "the trainer's --high (demo files only)"})
    candidates: int = knob(8, ge=2, doc="the trainer's --candidates (demo files only)")
    best_of: list[int] = field(default_factory=lambda: [4, 8], metadata={"doc": "the trainer's --best-of"})
    test_rewrites: str = knob("", doc="SUITE:SPLIT: score under LIBERO-Plus rewrites of each episode's instruction")


def action_verifier_main(argv: list[str]) -> int:
    """`etts eval action-verifier`."""
    prog = "etts eval action-verifier"
    args = parse_command(prog, "held-out pair accuracy and best-of-N pick of an action verifier",
                         ActionVerifierEvalConfig, argv, required=("data",))
    from etts.data.pairs import PreferenceData, load_preferences
    from etts.train.action_verifier import best_of_n, pair_accuracy
    from etts.verifiers.reward_net import RewardNet
    from etts.weights import resolve

    if args.part is not None and args.part >= len(args.data):
        raise SystemExit(f"{prog}: error: --part {args.part}: there are {len(args.data)} --data files")
    _threads()
    low = None if args.low is None else np.asarray(args.low, np.float64)
    high = None if args.high is None else np.asarray(args.high, np.float64)
    parts = [load_preferences(d, np.random.default_rng(args.seed), low, high, args.candidates) for d in args.data]
    data = PreferenceData.concat(parts)
    if args.test_rewrites:
        from etts.data.rewrites import rewrite_instructions, rewrite_table

        episodes = data.episodes if data.episodes is not None else np.arange(len(data.images))
        rewritten: list[Any] = rewrite_instructions(list(data.instructions), episodes, rewrite_table(args.test_rewrites),
                                                    1.0, args.seed + 1)
        data = replace(data, instructions=np.array(rewritten))
    _, val_idx = data.split(args.val_fraction, np.random.default_rng(args.seed))
    net = RewardNet.load(resolve(args.model))
    val = data.held_out_samples(args.val_fraction, np.random.default_rng(args.seed))
    if args.part is not None:
        start = sum(len(q.images) for q in parts[: args.part])
        mine = np.arange(start, start + len(parts[args.part].images))
        val = val[np.isin(val, mine)]
        val_idx = val_idx[np.isin(data.pairs[val_idx, 0], mine)]
    print(json.dumps({"model": args.model, "val_pairs": len(val_idx), "pair_accuracy": pair_accuracy(net, data, val_idx),
                      "best_of_n": best_of_n(net, data, val, tuple(args.best_of), seed=args.seed)}))
    return 0


Scorer = Callable[[int], np.ndarray]


def observation(data: Any, s: int) -> Any:
    """State `s` of a pairs file as the observation a verifier reads."""
    from etts.types import Observation

    if data.wrist is None or data.states is None:
        raise SystemExit("this pairs file keeps the agentview image only (no `wrist`, `states`): rebuild it with "
                         "`etts data action-pairs` to score a verifier that reads the whole observation")
    return Observation(images={"agentview": data.images[s], "wrist": data.wrist[s]}, state=data.states[s],
                       instruction=str(data.instructions[s]))


def reward_model(data: Any, folder: str) -> Scorer:
    from etts.verifiers.reward_net import RewardNet
    from etts.weights import resolve

    net = RewardNet.load(resolve(folder))
    return lambda s: np.asarray(net.score(data.images[s], str(data.instructions[s]), data.candidates[s]), np.float64)


def scene_action(data: Any, model: str, mode: str, trace: str) -> Scorer:
    from etts.reasoning.ecot import ECOT
    from etts.verifiers.consistency import SceneActionVerifierConfig

    verifier = SceneActionVerifierConfig(model=model, mode=mode, trace=trace).build()  # type: ignore[arg-type]

    def score(s: int) -> np.ndarray:
        obs, out = observation(data, s), np.zeros(data.candidates.shape[1])
        texts = data.reasoning[s] if data.reasoning is not None else np.full(len(out), "")
        for text in dict.fromkeys(texts.tolist()):  # one call per trace
            idx = np.flatnonzero(texts == text)
            parsed = ECOT.parse(text) if text else None
            out[idx] = verifier.score(obs, obs.instruction, parsed, data.candidates[s][idx])
        return out

    return score


def consensus(data: Any) -> Scorer:
    def score(s: int) -> np.ndarray:
        pol = np.flatnonzero(data.sources[s] == 0) if data.sources is not None else np.arange(data.candidates.shape[1])
        span = np.asarray(data.high, np.float64) - np.asarray(data.low, np.float64)
        centre = np.median(data.candidates[s][pol], axis=0)
        return -np.sqrt((((data.candidates[s] - centre) / span) ** 2).mean(1))

    return score


def rank_actions(data: Any, scorer: Scorer, best_of: int, seed: int) -> dict[str, float]:
    """One verifier's row of `etts eval action-verifiers` (see the module doc)."""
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


@dataclass
class ActionVerifiersEvalConfig:
    data: str = knob("", doc="a pairs .npz file (e.g. written by `etts data action-pairs`)")
    reward_model: list[str] = field(default_factory=list, metadata={"doc": "reward_model checkpoint folders"})
    scene: list[str] = field(default_factory=list, metadata={"doc": "reasoning-VLA folders for the scene_action verifier"})
    modes: str = knob("likelihood,distance", doc="scene_action modes, comma-separated")
    traces: str = knob("candidate", doc="scene_action traces (candidate, own), comma-separated")
    best_of: int = knob(4, ge=1, doc="N of the best-of-N pick")
    seed: int = 0
    json: str = knob("", doc="also write the rows to this file")


def action_verifiers_main(argv: list[str]) -> int:
    """`etts eval action-verifiers`."""
    args = parse_command("etts eval action-verifiers", "pair accuracy and best-of-N pick of several action "
                         "verifiers on every state of a pairs file", ActionVerifiersEvalConfig, argv, required=("data",))
    from etts.data.pairs import PreferenceData

    _threads()
    data = PreferenceData.load(args.data)
    rows: dict[str, Scorer] = {"consensus": consensus(data)}
    rows |= {f"reward_model:{f}": reward_model(data, f) for f in args.reward_model}
    rows |= {f"scene_action:{m}:{mode}:{trace}": scene_action(data, m, mode, trace) for m in args.scene
             for mode in args.modes.split(",") for trace in args.traces.split(",")}
    out = {}
    for name, scorer in rows.items():
        out[name] = rank_actions(data, scorer, args.best_of, args.seed)
        print(json.dumps({"verifier": name, "states": len(data.images), **out[name]}), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


def calibration_row(path: str | Path) -> str:
    """One `calibration.json` as a row of the `etts eval calibration` table."""
    from etts.calibration import Calibration, sigmoid

    c = Calibration.load(path)
    i = c.info
    lab, sig = i["held_out_labels"], i["held_out_labels_sigmoid"]
    q = i["raw_score_quantiles"]
    s_hat = " / ".join(f"{float(c(np.array(q[k]))):.3f}" for k in ("0.05", "0.5", "0.95"))
    s_sig = " / ".join(f"{float(sigmoid(np.array(q[k]))):.3f}" for k in ("0.05", "0.5", "0.95"))
    return (f"| {c.method} | {c.scale:.3f} | {c.bias:.3f} | {i['fit_samples']} / {i['held_out_samples']} | "
            f"{i['held_out_pair_accuracy']:.3f} | {i['held_out_pair_nll']:.3f} | {lab['nll']:.3f} / {sig['nll']:.3f} | "
            f"{lab['ece']:.3f} / {sig['ece']:.3f} | {s_hat} | {s_sig} |")


def calibration_main(argv: list[str]) -> int:
    """`etts eval calibration FILE...`: the Markdown table of the given `calibration.json` files."""
    import argparse

    p = argparse.ArgumentParser(prog="etts eval calibration", description="a Markdown table of action-verifier "
                                "calibrations (calibration.json files written by etts train calibrate-action-verifier)")
    p.add_argument("files", nargs="+", metavar="calibration.json")
    args = p.parse_args(argv)
    print("| method | a | b | states fit / held out | held-out pair acc. | held-out pair NLL | label NLL (fit / sigmoid) "
          "| label ECE (fit / sigmoid) | Ŝ_a at raw 5 / 50 / 95 % | sigmoid at raw 5 / 50 / 95 % |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for path in args.files:
        print(calibration_row(path))
    return 0
