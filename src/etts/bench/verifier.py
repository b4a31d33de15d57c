"""`etts bench verifier`: reasoning-verifier throughput on tiny Qwen2.5-VL models (candidates/s).

For each hidden size, one decision step of the VLM reasoning verifier (the paper's textual
prompt, current observation plus K historical observations, N E-CoT-like candidate traces) is
scored three ways on the transformers engine: one candidate per call (`single`), one plain
left-padded batch (`batched`) and one batch with the shared-prefix KV cache (`prefix`). The last
line printed is JSON: `{"64": {"single": ..., "batched": ..., "prefix": ...}, "256": {...}}`.
Each number is the best of `--repeats` runs, all three paths with the same torch thread count.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import numpy as np

from etts.types import HistoryEntry, JointPair, Observation, Reasoning

_WORDS = ["TASK:", "put", "the", "bowl", "on", "the", "plate.", "PLAN:", "1.", "locate", "the", "bowl", "2.", "grasp", "the", "bowl", "3.", "move", "to", "the", "plate", "4.", "release.", "VISIBLE", "OBJECTS:", "bowl", "[60,", "80,", "120,", "140],", "plate", "[150,", "90,", "210,", "150].", "SUBTASK:", "grasp", "the", "bowl.", "SUBTASK", "REASONING:", "the", "gripper", "is", "above", "the", "bowl", "and", "open.", "MOVE:", "move", "down.", "MOVE", "REASONING:", "the", "bowl", "is", "below", "the", "gripper.", "GRIPPER", "POSITION:", "[90,", "100]."]


def make_step(n: int, history: int, rng: np.random.Generator, size: int = 224) -> tuple:
    """A synthetic decision step: observation, instruction, `n` traces, `history` entries."""

    def image() -> np.ndarray:
        return rng.integers(0, 256, size=(size, size, 3), dtype=np.uint8)

    obs = Observation(images={"agentview": image()}, state=np.zeros(8, np.float32), instruction="", step=20)
    traces = []
    for _ in range(n):
        k = int(rng.integers(40, 60))
        traces.append(Reasoning(" ".join(rng.choice(_WORDS, size=k)), format="text"))
    hist = [
        HistoryEntry(JointPair(traces[0], np.zeros(7), 1, 0), Observation({"agentview": image()}, np.zeros(8), ""), 10 * i)
        for i in range(history)
    ]
    return obs, "put the bowl on the plate", traces, hist


def _best_time(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_hidden(
    hidden: int, candidates: int, history: int, repeats: int, seed: int, built: tuple | None = None
) -> dict[str, float]:
    """Candidates/s of the three paths for one tiny model width (`built`: a prebuilt (model, processor))."""
    from etts.backends.transformers import TransformersBackend
    from etts.models.tiny import build_tiny_vlm
    from etts.verifiers.vlm import VLMReasoningVerifier, VLMReasoningVerifierConfig

    model, processor = built or build_tiny_vlm(hidden=hidden, seed=seed)
    backend = TransformersBackend(model, processor)
    verifier = VLMReasoningVerifier(VLMReasoningVerifierConfig(history=history), backend)
    obs, instr, traces, hist = make_step(candidates, history, np.random.default_rng(seed))
    convs = [[verifier.prompt(obs, instr, r, hist)] for r in traces]
    a = np.array([r.p_yes for r in backend.score_yes_no(convs, use_prefix=False)])
    b = np.array([r.p_yes for r in backend.score_yes_no(convs, use_prefix=True)])
    if np.abs(a - b).max() > 1e-5:
        raise AssertionError(f"prefix-cached P(yes) differs from the plain batch by {np.abs(a - b).max():.2e}")
    t_single = _best_time(lambda: [backend.score_yes_no([c]) for c in convs], max(1, repeats // 2))
    t_batch = _best_time(lambda: backend.score_yes_no(convs, use_prefix=False), repeats)
    t_prefix = _best_time(lambda: backend.score_yes_no(convs, use_prefix=True), repeats)
    return {
        "single": round(candidates / t_single, 2),
        "batched": round(candidates / t_batch, 2),
        "prefix": round(candidates / t_prefix, 2),
    }


def main(argv: list[str]) -> int:
    """`etts bench verifier`."""
    ap = argparse.ArgumentParser(prog="etts bench verifier", description=__doc__.split("\n\n")[0])
    ap.add_argument("--candidates", type=int, default=16)
    ap.add_argument("--hidden", type=int, nargs="+", default=[64, 256])
    ap.add_argument("--history", type=int, default=2, help="historical observations in the prompt")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--threads", type=int, default=1,
        help="torch threads (default 1: stable numbers on a shared machine; 0: torch's default)",
    )
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    out = {}
    for h in args.hidden:
        out[str(h)] = bench_hidden(h, args.candidates, args.history, args.repeats, args.seed)
        print(f"hidden {h}: {out[str(h)]} candidates/s", flush=True)
    print(json.dumps(out))
    return 0
