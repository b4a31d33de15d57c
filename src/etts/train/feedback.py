"""`etts train feedback`: a tiny Qwen2.5-VL trained to write the critique of a rejected trace.

    etts train feedback --demos $DATA/demos/clean_t01 \
        --examples-from $DATA/verifier --out $DATA/advisor

The request is the advisor's own prompt (`VLMFeedbackAdvisor.prompt`: the paper's feedback
prompt with the trace drawn on the observation, a low verifier score and, for half of the
examples, an action-verifier score), encoded by the transformers engine; the target is
`etts.models.critique.critique(label, trace)` followed by `<|im_end|>`, trained with token
cross-entropy on the assistant turn. Held-out traces are answered through
`VLMAdvisorConfig(...).build().feedback` with greedy decoding. The run folder holds the
examples, `ckpt/` (resumed on rerun), `model/` (fp16) and `summary.json`.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from etts.config import knob
from etts.data import verifier_data as D
from etts.data.steps import Steps
from etts.models.critique import critique, parse_critique
from etts.train.command import parse_command, save_config
from etts.train.reasoning_verifier import RVTrainConfig, prepare
from etts.train.tiny_vlm import (
    TinyRunFiles,
    corpus_sample,
    fit,
    prompt_texts,
    save_fp16,
    start_from,
    tiny_model,
)
from etts.types import JointPair, Rejected
from etts.verifiers.vlm import VLMAdvisorConfig, VLMFeedbackAdvisor


@dataclass
class FBTrainConfig(TinyRunFiles):
    """`etts train feedback` (flags, `--config FILE.yaml` or `--set`; saved as `<out>/train_config.yaml`)."""

    examples_from: str = knob("", doc="reuse examples_{train,test}.jsonl of a verifier run folder")
    hidden: int = 64
    layers: int = 2
    max_pixels: int = 112 * 112
    vocab: int = 2048
    lr: float = 2e-3
    batch: int = 8
    max_steps: int = 600
    max_minutes: float = 30.0
    max_new_tokens: int = 64
    eval_examples: int = 40
    ckpt_every: int = 25
    stride: int = 16
    test_stride: int = 32
    seed: int = 0
    rewrites: str = knob("", doc="train under LIBERO-Plus rewrites of the demos' instructions, e.g. libero_goal:tune,train")
    test_rewrites: str = knob("", doc="the held-out episodes' rewrites (default: `rewrites`), e.g. libero_goal:eval")
    rewrite_share: float = knob(0.8, ge=0.0, le=1.0, doc="share of episodes whose instruction is rewritten")
    plan_critique: bool = knob(False, doc="critiques state the plan when a trace plans another task")


@dataclass
class Request:
    """One feedback request: the rejected trace at a step, its scores, and the wanted answer."""

    example: D.Example
    score: float
    action_score: float | None
    target: str


def requests(steps: Steps, examples: Sequence[D.Example], seed: int, plan: bool = False) -> list[Request]:
    """A request per example (scores drawn per example; half carry an action score). With `plan`,
    the wanted critique states the plan when the trace plans another task."""
    out = []
    for k, e in enumerate(examples):
        rng = np.random.default_rng([seed, k])
        action_score = float(rng.uniform(-2, 2)) if rng.random() < 0.5 else None
        target = critique(steps.labels[e.index], e.reasoning.fields, plan=plan)
        out.append(Request(e, float(rng.uniform(0.02, 0.5)), action_score, target))
    return out


def held_out_requests(steps: Steps, examples: Sequence[D.Example], seed: int, n: int, plan: bool = False,
                      plan_only: bool = False) -> list[Request]:
    """The held-out requests an advisor is scored on: `n` of the rejected examples, drawn by `seed`
    (with `plan_only`, among those whose wanted critique states the plan)."""
    every = requests(steps, [e for e in examples if e.label == 0], seed + 1, plan or plan_only)
    if plan_only:
        every = [r for r in every if parse_critique(r.target)["plan"] is not None]
    pick = np.random.default_rng(seed).permutation(len(every))[:n]
    return [every[i] for i in sorted(pick)]


def advisor_prompt(advisor: VLMFeedbackAdvisor, steps: Steps, r: Request) -> Any:
    """The advisor's user message for `r` (the executed action shown is the expert's)."""
    i = r.example.index
    pair = JointPair(r.example.reasoning, steps.actions[i], batch=0, index=0)
    return advisor.prompt(Rejected(D.observation(steps, i), steps.instructions[i], pair, r.score, r.action_score))


def lm_inputs(advisor: VLMFeedbackAdvisor, steps: Steps, batch: Sequence[Request]) -> dict[str, torch.Tensor]:
    """Left-padded prompt + target ids (the generation layout of the engine) and `labels`."""
    backend: Any = advisor.backend
    tok = backend.tokenizer
    encs = backend.encode([[advisor_prompt(advisor, steps, r)] for r in batch])
    eos = int(tok.convert_tokens_to_ids("<|im_end|>"))
    targets = [[*tok(r.target, add_special_tokens=False)["input_ids"], eos] for r in batch]
    width = max(len(e.ids) + len(t) for e, t in zip(encs, targets, strict=True))
    ids = torch.full((len(batch), width), backend.pad_id, dtype=torch.long)
    labels = torch.full_like(ids, -100)
    mask = torch.zeros_like(ids)
    for b, (e, t) in enumerate(zip(encs, targets, strict=True)):
        seq = e.ids + t
        ids[b, width - len(seq) :] = torch.tensor(seq)
        mask[b, width - len(seq) :] = 1
        labels[b, width - len(t) :] = torch.tensor(t)
    model = backend.model
    images = [im for e in encs for im in e.images]
    return {
        "input_ids": ids, "attention_mask": mask, "labels": labels,
        "mm_token_type_ids": (ids == model.config.image_token_id).int(),
        "pixel_values": torch.cat([p for p, _ in images]), "image_grid_thw": torch.stack([g for _, g in images]),
    }


def judge(text: str, label: dict[str, Any], target: str) -> dict[str, bool]:
    """Exact match, whether the critique states the correct subtask and move, and (where the wanted
    critique states a plan) whether it states the correct plan."""
    asked = parse_critique(text)
    out = {
        "exact": text.strip() == target,
        "subtask": asked["subtask"] is not None and asked["subtask"] == str(label.get("subtask")),
        "move": asked["move"] is not None and asked["move"] == str(label.get("move")),
    }
    wanted = parse_critique(target)["plan"]
    if wanted is not None:
        out["plan"] = asked["plan"] == wanted
    return out


def evaluate(advisor: VLMFeedbackAdvisor, steps: Steps, reqs: Sequence[Request]) -> dict[str, Any]:
    """Greedy critiques through `advisor.feedback` -> exact / subtask / move rates (and the plan rate
    over the requests whose wanted critique states one), ms per call."""
    hits: dict[str, list[bool]] = {"exact": [], "subtask": [], "move": []}
    samples: list[dict[str, str]] = []
    t0 = time.perf_counter()
    for r in reqs:
        i = r.example.index
        pair = JointPair(r.example.reasoning, steps.actions[i], batch=0, index=0)
        text = advisor.feedback(Rejected(D.observation(steps, i), steps.instructions[i], pair, r.score, r.action_score))
        for k, v in judge(text, steps.labels[i], r.target).items():
            hits.setdefault(k, []).append(v)
        if len(samples) < 5:
            samples.append({"generated": text, "target": r.target})
    ms = 1000 * (time.perf_counter() - t0) / max(1, len(reqs))
    return {**{k: float(np.mean(v)) if v else float("nan") for k, v in hits.items()}, "ms_per_call": ms, "n": len(reqs), "samples": samples}


def advisor_config(cfg: FBTrainConfig, model: str = "") -> VLMAdvisorConfig:
    """The inference config this advisor is trained for."""
    from etts.backends.config import TransformersBackendConfig

    return VLMAdvisorConfig(
        backend=TransformersBackendConfig(model=model or "tiny:64", device="cpu"),
        max_new_tokens=cfg.max_new_tokens, temperature=0.0, visual_prompt=True,
    )


def build_advisor(
    cfg: FBTrainConfig, path: Path | None = None, steps: Steps | None = None, reqs: Sequence[Request] = ()
) -> VLMFeedbackAdvisor:
    """An advisor around the model saved at `path`, or a fresh tiny one whose tokenizer is also
    trained on the prompts and critiques of `reqs` (at `steps`)."""
    from etts.backends.transformers import TransformersBackend

    def corpus() -> list[str]:
        assert steps is not None
        bare = VLMFeedbackAdvisor(advisor_config(cfg), backend=None)  # type: ignore[arg-type]
        texts = prompt_texts([[advisor_prompt(bare, steps, r)] for r in corpus_sample(reqs, cfg.seed)])
        return texts + [r.target for r in reqs[:2000]]

    model, proc = tiny_model(cfg, path, corpus if steps is not None and reqs else None)
    return VLMFeedbackAdvisor(advisor_config(cfg), TransformersBackend(model, proc))


def train(
    advisor: VLMFeedbackAdvisor, steps: Steps, reqs: Sequence[Request], cfg: FBTrainConfig,
    out: Path | None = None, log: bool = False,
) -> dict[str, Any]:
    """AdamW on the critique tokens (`tiny_vlm.fit`); resumes from `out/ckpt`."""
    backend: Any = advisor.backend
    return fit(backend, reqs, lambda batch: backend.model(**lm_inputs(advisor, steps, batch)).loss, cfg, out, log)


def main(argv: list[str]) -> int:
    """`etts train feedback`."""
    cfg = parse_command("etts train feedback", (__doc__ or "").splitlines()[0], FBTrainConfig, argv,
                        required=("demos", "out"))
    args = cfg
    torch.set_num_threads(1)
    torch.manual_seed(cfg.seed)
    out = Path(cfg.out)
    save_config(cfg, out)
    for name in ("train", "test"):
        src = Path(args.examples_from) / f"examples_{name}.jsonl"
        if args.examples_from and src.is_file() and not (out / src.name).is_file():
            shutil.copy(src, out / src.name)
    t_start = time.perf_counter()
    rv = RVTrainConfig(stride=cfg.stride, test_stride=cfg.test_stride, seed=cfg.seed, rewrites=cfg.rewrites,
                       test_rewrites=cfg.test_rewrites, rewrite_share=cfg.rewrite_share, plan_check=cfg.plan_critique)
    train_steps, test_steps, train_ex, test_ex = prepare(args.demos, args.policy, out, rv, args.cache or str(out / "steps128.npz"))
    # The advisor is asked about rejected traces: the negatives, plus a few sound ones.
    chosen = [e for e in train_ex if e.label == 0 or e.kind == "policy_pos"]
    train_req = requests(train_steps, chosen, cfg.seed, cfg.plan_critique)
    test_req = held_out_requests(test_steps, test_ex, cfg.seed, cfg.eval_examples, cfg.plan_critique)
    data_s = time.perf_counter() - t_start
    print(json.dumps({"train_requests": len(train_req), "test_requests": len(test_req), "data_s": round(data_s, 1)}), flush=True)
    advisor = build_advisor(cfg, start_from(out, args.init), train_steps, train_req)
    state = train(advisor, train_steps, train_req, cfg, out, log=True)
    backend: Any = advisor.backend
    save_fp16(backend.model, backend.processor, out / "model")
    final = advisor_config(cfg, str(out / "model")).build()  # the inference path, from the fp16 folder
    metrics = evaluate(final, test_steps, test_req)
    summary = {
        "config": asdict(cfg), "policy": args.policy, "demos": args.demos, "steps": state["step"],
        "train_s": round(state["train_s"], 1), "data_s": round(data_s, 1), "this_run_s": round(time.perf_counter() - t_start, 1),
        "final_loss": float(np.mean(state["losses"][-20:])) if state["losses"] else None,
        "train_requests": len(train_req), "held_out": metrics, "params": sum(p.numel() for p in backend.model.parameters()),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: metrics[k] for k in ("exact", "subtask", "move", "plan", "ms_per_call") if k in metrics}))
    return 0
