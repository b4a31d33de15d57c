"""`etts train reasoning-verifier`: a tiny Qwen2.5-VL trained to answer the verifier's question.

    etts train reasoning-verifier --demos $DATA/demos/clean_t01 \
        --policy etts:weights/policy --out $DATA/verifier

Examples come from `etts.data.verifier_data` (label traces and agreeing policy samples are
"yes", corrupted labels and disagreeing policy samples "no"). Each prompt is built by
`VLMReasoningVerifier.prompt` and encoded by the transformers engine, and the loss is the
cross-entropy of the first assistant token ("yes"/"no") over the whole vocabulary: exactly the
distribution `score_yes_no` reads P(yes) from. Held-out episodes are scored through
`VLMReasoningVerifier.score` (prefix cache on) for AUROC per negative kind and ms per trace.
The run folder holds `examples_*.jsonl`, `ckpt/` (model + optimiser, resumed on rerun),
`model/` (the final HF folder, fp16) and `summary.json`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from etts.config import knob
from etts.data import verifier_data as D
from etts.data.steps import Steps, split_episodes
from etts.eval.labels import reasoning_label
from etts.train.command import parse_command, save_config
from etts.train.tiny_vlm import (
    TinyRunFiles,
    corpus_sample,
    fit,
    prompt_texts,
    save_fp16,
    start_from,
    tiny_model,
)
from etts.verifiers.vlm import VLMReasoningVerifier, VLMReasoningVerifierConfig


@dataclass
class RVTrainConfig(TinyRunFiles):
    """`etts train reasoning-verifier` (flags, `--config FILE.yaml` or `--set`; saved as
    `<out>/train_config.yaml`). The verifier prompt settings are the inference config's.

    The defaults are the recipe of the shipped verifier's first training stage; the later stages
    fine-tune it with `--init` (docs/libero-object-control.md, "How each shipped model was made").
    """

    hidden: int = 64
    layers: int = 2
    max_pixels: int = 112 * 112
    vocab: int = 2048
    lm_weight: float = 0.5
    history: int = 2
    camera: str = "agentview"
    lr: float = 2e-3
    batch: int = 2  # demo steps per batch: all traces of a step go in together
    max_steps: int = 1800
    max_minutes: float = 150.0
    stride: int = 6
    test_stride: int = 32
    held_out: float = 0.2
    n_policy: int = 8
    n_corrupt: int = 2
    ckpt_every: int = 50
    seed: int = 0
    rewrites: str = knob("", doc="train under LIBERO-Plus rewrites of the demos' instructions, e.g. libero_goal:tune,train")
    test_rewrites: str = knob("", doc="the held-out episodes' rewrites (default: `rewrites`), e.g. libero_goal:eval")
    rewrite_share: float = knob(0.8, ge=0.0, le=1.0, doc="share of episodes whose instruction is rewritten")
    plan_check: bool = knob(False, doc="a policy sample with another plan is unsound; wrong_plan negatives")


def verifier_config(cfg: RVTrainConfig, model: str = "") -> VLMReasoningVerifierConfig:
    """The inference config this verifier is trained for."""
    from etts.backends.config import TransformersBackendConfig

    return VLMReasoningVerifierConfig(
        backend=TransformersBackendConfig(model=model or "tiny:64", device="cpu"),
        prompt="textual", history=cfg.history, history_images=False, visual_prompt=True, camera=cfg.camera,
    )


def auroc(scores: Sequence[float] | np.ndarray, labels: Sequence[int] | np.ndarray) -> float:
    """Area under the ROC curve (ties count half); nan without both classes."""
    s, y = np.asarray(scores, np.float64), np.asarray(labels, bool)
    pos, neg = s[y], s[~y]
    if not len(pos) or not len(neg):
        return float("nan")
    greater = (pos[:, None] > neg[None]).mean()
    ties = (pos[:, None] == neg[None]).mean()
    return float(greater + 0.5 * ties)


def conversations(verifier: VLMReasoningVerifier, steps: Steps, examples: Sequence[D.Example], k: int) -> list[Any]:
    """The verifier conversations of `examples` (one user message each)."""
    return [
        [verifier.prompt(D.observation(steps, e.index), steps.instructions[e.index], e.reasoning, D.history(steps, e.index, k))]
        for e in examples
    ]


def encode(verifier: VLMReasoningVerifier, steps: Steps, examples: Sequence[D.Example], k: int) -> list[Any]:
    """The engine's encodings of the verifier prompts of `examples`."""
    return verifier.backend.encode(conversations(verifier, steps, examples, k))  # type: ignore[attr-defined]


def trace_targets(encs: Sequence[Any], ids: torch.Tensor) -> tuple[int, torch.Tensor]:
    """Next-token targets over the judged trace (the text after each prompt's last image).

    `ids` is the left-padded batch (B, T). Returns (start, targets): targets (B, T-1-start) are
    the ids at positions start+1.. with -100 before each sequence's trace.
    """
    width = ids.shape[1]
    first = [width - len(e.ids) + (e.spans[-1][1] if e.spans else 0) for e in encs]
    start = min(first)
    nxt = ids[:, start + 1 :].clone()
    for b, f in enumerate(first):
        nxt[b, : f - start] = -100
    return start, nxt


def loss_on(
    verifier: VLMReasoningVerifier, steps: Steps, batch: Sequence[D.Example], k: int, lm_weight: float = 0.0
) -> torch.Tensor:
    """Cross-entropy of the answer token ("yes" for sound traces, else "no"), plus `lm_weight`
    times the next-token loss over the sound traces.

    The auxiliary language-model loss is what lets a model trained from scratch learn to read
    the prompt: predicting a sound trace means copying most of it from the history and reading
    the rest from the image, and the heads that do so are the ones that notice where an
    unsound trace departs from what they predict.
    """
    from etts.backends.hf_forward import hidden_states_plain

    backend: Any = verifier.backend
    encs = encode(verifier, steps, batch, k)
    hidden, ids = hidden_states_plain(backend.model, encs, backend.pad_id)
    head = backend.model.get_output_embeddings()
    yes, no = backend.tokenizer.encode("yes")[0], backend.tokenizer.encode("no")[0]
    target = torch.tensor([yes if e.label else no for e in batch])
    loss = torch.nn.functional.cross_entropy(head(hidden[:, -1]).float(), target)
    if lm_weight <= 0:
        return loss
    start, nxt = trace_targets(encs, ids)
    nxt[torch.tensor([not e.label for e in batch])] = -100
    if bool((nxt != -100).any()):
        logits = head(hidden[:, start:-1]).float()
        loss = loss + lm_weight * torch.nn.functional.cross_entropy(logits.flatten(0, 1), nxt.flatten(), ignore_index=-100)
    return loss


def by_step(examples: Sequence[D.Example]) -> dict[int, list[D.Example]]:
    """`examples` grouped by demo step, in first-seen order."""
    out: dict[int, list[D.Example]] = {}
    for e in examples:
        out.setdefault(e.index, []).append(e)
    return out


def evaluate(verifier: VLMReasoningVerifier, steps: Steps, examples: Sequence[D.Example], k: int) -> dict[str, Any]:
    """Scores every example through `verifier.score` (one call per step) -> AUROC (overall, per
    negative kind, and among the policy's own samples: what E-TTS ranks) and ms per trace."""
    scores, labels, kinds, objects = [], [], [], []
    t0 = time.perf_counter()
    for i, group in by_step(examples).items():
        obs = D.observation(steps, i)
        p = verifier.score(obs, steps.instructions[i], [e.reasoning for e in group], D.history(steps, i, k))
        scores += p.values.tolist()
        labels += [e.label for e in group]
        kinds += [e.kind for e in group]
        objects += [reasoning_label(obs, e.reasoning) if e.kind in ("policy", "policy_pos") else None for e in group]
    ms = 1000 * (time.perf_counter() - t0) / max(1, len(scores))
    s, y, kd = np.array(scores), np.array(labels), np.array(kinds)
    pos = y == 1
    negatives = sorted({str(c) for c in kd[~pos]})
    per_kind = {c: auroc(np.r_[s[pos], s[kd == c]], np.r_[y[pos], y[kd == c]]) for c in negatives}
    sampled = np.isin(kd, ["policy", "policy_pos"])  # what E-TTS ranks at test time
    # among the policy's samples: those heading for the instruction's objects vs those that are not
    # (`etts.eval.labels`, the label the run report checks S_c against in closed loop)
    right_object = np.array([o is True for o in objects])
    has_object = np.array([o is not None for o in objects])
    return {
        "auroc": auroc(s, y), "auroc_per_negative": per_kind, "ms_per_trace": ms, "n": len(scores),
        "auroc_policy_samples": auroc(s[sampled], y[sampled]), "n_policy_samples": int(sampled.sum()),
        "auroc_policy_objects": auroc(s[has_object], right_object[has_object]),
        "n_policy_wrong_object": int((has_object & ~right_object).sum()),
        "mean_p_yes": {str(c): float(s[kd == c].mean()) for c in sorted(set(kinds))},
        "accuracy@0.5": float(((s > 0.5) == pos).mean()) if len(s) else float("nan"),
    }


def _examples(out: Path, name: str, steps: Steps, stride: int, cfg: RVTrainConfig, policy: Any) -> list[D.Example]:
    path = out / f"examples_{name}.jsonl"
    if path.is_file():
        return D.load_examples(path)
    rng = np.random.default_rng(cfg.seed + (name == "test"))
    idx = D.sample_indices(steps, stride, rng)
    ex = D.build_examples(steps, idx, rng, policy, cfg.n_policy, cfg.n_corrupt, log_every=200, plan=cfg.plan_check)
    D.save_examples(ex, path)
    return ex


def prepare(demos: str, policy_ckpt: str, out: Path, cfg: RVTrainConfig, cache: str | None = None) -> tuple[Steps, Steps, list[D.Example], list[D.Example]]:
    """(train steps, held-out steps, train examples, held-out examples), reusing `out`'s files."""
    steps = D.load_steps_cached(demos, cache)
    train, test = split_episodes(steps, cfg.held_out, np.random.default_rng(cfg.seed))
    if cfg.rewrites or cfg.test_rewrites:
        from etts.data.rewrites import rewrite_steps, rewrite_table

        train_table = rewrite_table(cfg.rewrites) if cfg.rewrites else {}
        test_table = rewrite_table(cfg.test_rewrites) if cfg.test_rewrites else train_table
        train = rewrite_steps(train, train_table, cfg.rewrite_share, cfg.seed)
        test = rewrite_steps(test, test_table, cfg.rewrite_share, cfg.seed + 1)
    policy = None
    if policy_ckpt and not (out / "examples_test.jsonl").is_file():
        from etts.policies.embedded import EmbeddedECoTConfig

        policy = EmbeddedECoTConfig(checkpoint=policy_ckpt, reasoning_temperature=1.0).build()
    return train, test, _examples(out, "train", train, cfg.stride, cfg, policy), _examples(out, "test", test, cfg.test_stride, cfg, policy)


def build_verifier(
    cfg: RVTrainConfig, path: Path | None = None, steps: Steps | None = None, examples: Sequence[D.Example] = ()
) -> VLMReasoningVerifier:
    """A verifier around the model saved at `path`, or a fresh tiny one whose tokenizer is also
    trained on the prompts of `examples` (at `steps`)."""
    from etts.backends.transformers import TransformersBackend

    def corpus() -> list[str]:
        assert steps is not None
        bare = VLMReasoningVerifier(verifier_config(cfg), backend=None)  # type: ignore[arg-type]
        return prompt_texts(conversations(bare, steps, corpus_sample(examples, cfg.seed), cfg.history))

    model, proc = tiny_model(cfg, path, corpus if steps is not None and examples else None)
    return VLMReasoningVerifier(verifier_config(cfg), TransformersBackend(model, proc, prefix_cache=True))


def train(
    verifier: VLMReasoningVerifier, steps: Steps, examples: Sequence[D.Example], cfg: RVTrainConfig,
    out: Path | None = None, log: bool = False,
) -> dict[str, Any]:
    """AdamW on the answer-token cross-entropy (`tiny_vlm.fit`); resumes from `out/ckpt`.

    A batch is `cfg.batch` demo steps with all their traces: sound and unsound traces of the
    same scene and history side by side, so the gradient sees what separates them.
    """
    groups = list(by_step(examples).values())
    return fit(
        verifier.backend, groups,
        lambda batch: loss_on(verifier, steps, [e for g in batch for e in g], cfg.history, cfg.lm_weight), cfg, out, log,
    )


def main(argv: list[str]) -> int:
    """`etts train reasoning-verifier`."""
    cfg = parse_command("etts train reasoning-verifier", (__doc__ or "").splitlines()[0], RVTrainConfig, argv,
                        required=("demos", "out"))
    args = cfg
    torch.set_num_threads(1)
    torch.manual_seed(cfg.seed)
    out = Path(cfg.out)
    save_config(cfg, out)
    t_start = time.perf_counter()
    train_steps, test_steps, train_ex, test_ex = prepare(args.demos, args.policy, out, cfg, args.cache or str(out / "steps128.npz"))
    data_s = time.perf_counter() - t_start
    print(json.dumps({"train_examples": len(train_ex), "test_examples": len(test_ex), "data_s": round(data_s, 1)}), flush=True)
    verifier = build_verifier(cfg, start_from(out, args.init), train_steps, train_ex)
    state = train(verifier, train_steps, train_ex, cfg, out, log=True)
    backend: Any = verifier.backend
    save_fp16(backend.model, backend.processor, out / "model")
    final = build_verifier(cfg, out / "model")  # scored as loaded from the fp16 folder
    metrics = evaluate(final, test_steps, test_ex, cfg.history)
    summary = {
        "config": asdict(cfg), "policy": args.policy, "demos": args.demos, "steps": state["step"],
        "train_s": round(state["train_s"], 1), "data_s": round(data_s, 1), "this_run_s": round(time.perf_counter() - t_start, 1),
        "final_loss": float(np.mean(state["losses"][-20:])) if state["losses"] else None,
        "train_examples": len(train_ex), "test_examples": len(test_ex), "held_out": metrics,
        "params": sum(p.numel() for p in backend.model.parameters()),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({
        "auroc": metrics["auroc"], "auroc_policy_samples": metrics["auroc_policy_samples"],
        "per_negative": metrics["auroc_per_negative"], "ms_per_trace": metrics["ms_per_trace"],
    }))
    return 0
