"""`etts bench engine`: the engine's own overhead per decision (time outside model calls).

Runs E-TTS with the paper's defaults (M = N = 20) on tabletop with the scripted components and
reports, from `StepRecord.timings`, the wall time per decision spent outside policy, verifier and
advisor calls. The last line printed is JSON.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from etts.engine.strategies import EttsConfig
from etts.engine.tts_policy import TTSPolicy
from etts.envs.tabletop import TabletopEnv
from etts.policies.tabletop import TabletopScriptedPolicy
from etts.verifiers.scripted import TabletopActionOracle, TabletopAdvisorOracle, TabletopReasoningOracle


def measure(decisions: int, threshold: float, seed: int) -> dict[str, float]:
    env = TabletopEnv()
    cfg = EttsConfig(interval=1, verify_first_step=True, threshold=threshold)
    tts = TTSPolicy(TabletopScriptedPolicy(), cfg.build(), TabletopReasoningOracle(0.25, 0),
                    TabletopActionOracle(1.5, 1), TabletopAdvisorOracle(), seed=seed)
    engine: list[float] = []
    total: list[float] = []
    cands: list[int] = []
    batches: list[int] = []
    episode = 0
    obs = env.reset("tabletop/0", episode, seed)
    tts.reset(seed)
    t0 = time.perf_counter()
    while len(engine) < decisions:
        rec = tts.step(obs)
        engine.append(rec.timings["engine"])
        total.append(rec.timings["total"])
        cands.append(len(rec.decision.candidates))
        batches.append(rec.decision.batches)
        res = env.step(rec.decision.action)
        obs = res.observation
        if res.done:
            episode += 1
            obs = env.reset("tabletop/0", episode, seed)
            tts.reset(seed + episode)
    wall = time.perf_counter() - t0
    e = np.array(engine) * 1e3
    return {
        "decisions": decisions,
        "threshold": threshold,
        "engine_ms_mean": float(e.mean()),
        "engine_ms_p50": float(np.percentile(e, 50)),
        "engine_ms_p95": float(np.percentile(e, 95)),
        "engine_us_per_candidate": float((np.array(engine) / np.array(cands)).mean() * 1e6),
        "decision_ms_mean": float(np.mean(total) * 1e3),
        "candidates_per_decision": float(np.mean(cands)),
        "batches_per_decision": float(np.mean(batches)),
        "wall_s": wall,
    }


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="etts bench engine", description=__doc__)
    p.add_argument("--decisions", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    rows = {f"eta={eta}": measure(args.decisions, eta, args.seed) for eta in (0.4, 1.01)}
    for k, r in rows.items():
        print(f"{k}: engine {r['engine_ms_mean']:.3f} ms/decision (p95 {r['engine_ms_p95']:.3f}), "
              f"{r['candidates_per_decision']:.0f} candidates, decision {r['decision_ms_mean']:.2f} ms")
    print(json.dumps(rows))
    return 0
