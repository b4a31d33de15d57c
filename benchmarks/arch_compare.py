"""Can a tiny Qwen2.5-VL writing E-CoT text + 256-bin action tokens learn
LIBERO control on this CPU, compared with the structured `ReasoningVLA`, at the same wall-clock budget?

Option (a): `etts.models.tiny.build_tiny_vlm` (random init), chat = two images + the E-CoT question,
answer = the label's E-CoT text, ``ACTION:`` and 7 action tokens (the last 256 ids of the padded vocab,
as the reward model uses), loss on the answer only. Held-out action MSE is read teacher-forced (label
reasoning in context): the expected action under the 256-way softmax at each action position, the
cheapest possible decode, so the number is an upper bound on what (a) achieves.

    python benchmarks/arch_compare.py --demos $DATA/demos/two_tasks_24 --minutes 5
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np
import torch

from etts.data.steps import Steps, load_steps, split_episodes
from etts.reasoning.ecot import ECOT


def _encode(processor: Any, steps: Steps, idx: np.ndarray, n_vocab: int) -> list[dict[str, Any]]:
    from PIL import Image

    tok = processor.tokenizer
    out = []
    for i in idx:
        msgs = [{"role": "user", "content": [{"type": "image"}, {"type": "image"}, {"type": "text", "text": ECOT.question(steps.instructions[i])}]}]
        prompt = processor.apply_chat_template(msgs, add_generation_prompt=True)
        enc = processor(text=[prompt], images=[Image.fromarray(steps.agentview[i]), Image.fromarray(steps.wrist[i])], return_tensors="pt")
        answer = ECOT.format(steps.labels[i]) + " ACTION:"
        ans_ids = tok.encode(answer, add_special_tokens=False)
        bins = np.clip(((steps.actions[i] + 1) / 2 * 256).astype(int), 0, 255)
        act_ids = [n_vocab + int(b) for b in bins]
        ids = enc["input_ids"][0].tolist() + ans_ids + act_ids
        labels = [-100] * enc["input_ids"].shape[1] + ans_ids + act_ids
        out.append({"ids": ids, "labels": labels, "pix": enc["pixel_values"], "grid": enc["image_grid_thw"], "n_act": len(act_ids)})
    return out


def _collate(items: list[dict[str, Any]], pad: int) -> dict[str, torch.Tensor]:
    n = max(len(it["ids"]) for it in items)
    ids = torch.full((len(items), n), pad)
    lab = torch.full((len(items), n), -100)
    mask = torch.zeros((len(items), n), dtype=torch.long)
    for k, it in enumerate(items):
        m = len(it["ids"])
        ids[k, :m], lab[k, :m], mask[k, :m] = torch.tensor(it["ids"]), torch.tensor(it["labels"]), 1
    return {"input_ids": ids, "labels": lab, "attention_mask": mask,
            "pixel_values": torch.cat([it["pix"] for it in items]), "image_grid_thw": torch.cat([it["grid"] for it in items])}


@torch.no_grad()
def _action_mse(model: Any, items: list[dict[str, Any]], targets: np.ndarray, n_vocab: int, pad: int) -> float:
    model.eval()
    centres = (torch.arange(256).float() + 0.5) / 256 * 2 - 1
    err = []
    for lo in range(0, len(items), 8):
        chunk = items[lo : lo + 8]
        b = _collate(chunk, pad)
        b.pop("labels")
        logits = model(**b).logits
        for k, it in enumerate(chunk):
            m = len(it["ids"])
            pos = torch.arange(m - it["n_act"] - 1, m - 1)  # logits predicting the action tokens
            probs = torch.softmax(logits[k, pos, n_vocab : n_vocab + 256], -1)
            err.append(float((((probs * centres).sum(-1).numpy() - targets[lo + k]) ** 2).mean()))
    model.train()
    return float(np.mean(err))


def run_tiny_vlm(train: Steps, test: Steps, minutes: float, hidden: int, layers: int, batch: int, seed: int) -> dict[str, Any]:
    from etts.models.tiny import build_tiny_vlm

    model, processor = build_tiny_vlm(hidden=hidden, layers=layers, seed=seed)
    n_vocab = len(processor.tokenizer)
    pad = int(processor.tokenizer.pad_token_id)
    t0 = time.perf_counter()
    tr = _encode(processor, train, np.arange(len(train)), n_vocab)
    te_idx = np.arange(0, len(test), 4)
    te = _encode(processor, test, te_idx, n_vocab)
    encode_s = time.perf_counter() - t0
    seq = [len(it["ids"]) for it in tr]
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model.train()
    rng = np.random.default_rng(seed)
    steps, samples, t0, curve = 0, 0, time.perf_counter(), []
    while time.perf_counter() - t0 < 60 * minutes:
        idx = rng.choice(len(tr), size=batch, replace=False)
        loss = model(**_collate([tr[i] for i in idx], pad)).loss
        opt.zero_grad()
        loss.backward()
        opt.step()
        steps, samples = steps + 1, samples + batch
        if steps % 50 == 0:
            curve.append({"samples": samples, "s": round(time.perf_counter() - t0, 1), "loss": round(float(loss), 3)})
            print(json.dumps(curve[-1]), flush=True)
    wall = time.perf_counter() - t0
    mse = _action_mse(model, te, test.actions[te_idx], n_vocab, pad)
    return {
        "arch": "tiny_qwen2_5_vl", "hidden": hidden, "layers": layers,
        "params": sum(p.numel() for p in model.parameters()),
        "seq_len_mean": float(np.mean(seq)), "encode_s": round(encode_s, 1),
        "train_wall_s": round(wall, 1), "samples_seen": samples,
        "epoch_s_est": round(wall / samples * len(tr), 1), "epochs": round(samples / len(tr), 2),
        "held_out_action_mse_teacher_forced": round(mse, 5), "curve": curve[-5:],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--demos", required=True)
    p.add_argument("--minutes", type=float, default=5.0)
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--layers", type=int, default=2)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    steps = load_steps(args.demos, image_size=128)
    train, test = split_episodes(steps, 0.2, np.random.default_rng(args.seed))
    base = float(((test.actions - train.actions.mean(0)) ** 2).mean(1).mean())
    res = run_tiny_vlm(train, test, args.minutes, args.hidden, args.layers, args.batch, args.seed)
    res["held_out_mse_of_mean_action"] = round(base, 5)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
