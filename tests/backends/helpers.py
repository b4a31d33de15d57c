"""Shared tiny models and conversations for the backend, verifier and training tests."""

from __future__ import annotations

import functools

import numpy as np

from etts.backends.base import Message, user

HIDDEN = 32


@functools.cache
def tiny(hidden: int = HIDDEN, seed: int = 0):
    """(model, processor) of a tiny Qwen2.5-VL, built once per test session."""
    from etts.models.tiny import build_tiny_vlm

    return build_tiny_vlm(hidden=hidden, seed=seed)


@functools.cache
def backend(hidden: int = HIDDEN):
    from etts.backends.transformers import TransformersBackend

    model, processor = tiny(hidden)
    return TransformersBackend(model, processor)


def image(seed: int, size: int = 64) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(size, size, 3), dtype=np.uint8)


def verifier_convs(n: int = 5, with_suffix_image: bool = True) -> list[list[Message]]:
    """Conversations sharing a long prefix (system text + one image), differing suffixes."""
    head = (
        "You are an expert robot task supervisor. Overall Objective: put the bowl on the plate. "
        "Current observation: "
    )
    convs = [[user(head, image(0), f"Reasoning: move the gripper {'left ' * (k + 1)}then down.")] for k in range(n)]
    if with_suffix_image:
        convs.append([user(head, image(0), "Visual prompt: ", image(7), "Reasoning: grasp the bowl.")])
    return convs


def teach_yes_no(model, processor, steps: int = 12, lr: float = 3e-2) -> None:
    """A few optimiser steps so that "yes"/"no" carry most of the next-token mass (then the
    top-20 log-probabilities an OpenAI-style server returns contain both answers)."""
    import torch

    from etts.backends.hf_forward import _last_hidden_plain
    from etts.backends.transformers import TransformersBackend

    be = TransformersBackend(model, processor)
    encs = be.encode(verifier_convs(4))
    model.model.visual.requires_grad_(False)  # teach the decoder only; vision features cached
    cache: dict = {}
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=lr)
    model.train()
    for _ in range(steps):
        logits = model.get_output_embeddings()(_last_hidden_plain(model, encs, be.pad_id, cache))
        p = torch.softmax(logits.float(), -1)
        loss = -torch.log(p[:, be.yes_ids + be.no_ids].sum(-1)).mean() + (p[:, be.yes_ids].sum(-1) - 0.6).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.model.visual.requires_grad_(True)
    model.eval()
