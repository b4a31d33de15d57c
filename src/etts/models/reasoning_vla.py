"""A small reasoning VLA: conv encoders, structured E-CoT reasoning heads, a reasoning-conditioned action head.

Inputs are only what a real VLA sees: agentview and wrist images, proprio (8 floats) and the
instruction (plus optional supervisor feedback), both as hashed bags of words. The reasoning is
sampled field by field, each head conditioned on the fields before it (plan -> subtask -> subtask
reasoning -> move -> gripper points; boxes per known object), and rendered to E-CoT text by
`etts.reasoning.ecot`. The action head sees a narrow projection of the observation features plus
the embedded reasoning, so the reasoning carries the decision: change the move or the points and the
action changes. Actions are 7 x 256-bin categoricals (E-CoT's action tokens), so N actions per
trace are sampled with temperature.
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import torch
from torch import nn
from torch.nn import functional as F

from etts.models.vocab import REASONING_FIELDS, Vocab

_WORD = re.compile(r"[a-z0-9]+")


@dataclass
class ReasoningVLAConfig:
    """Sizes of the model (JSON-serialised next to the weights)."""

    image_size: int = 64
    channels: int = 32
    hidden: int = 256
    text_buckets: int = 1024
    text_dim: int = 32
    emb: int = 16
    coord_size: int = 256
    coord_bins: int = 64
    n_points: int = 5
    action_dim: int = 7
    action_bins: int = 256
    obs_bottleneck: int = 32
    film: bool = True
    plan_mask: bool = True
    text_scope: Literal["all", "reasoning", "plan"] = "all"
    state_mean: list[float] = field(default_factory=lambda: [0.0] * 8)
    state_std: list[float] = field(default_factory=lambda: [1.0] * 8)


_NEGATED = re.compile(r",?\s*\bnot\b[^.;]*")


def directive(feedback: str) -> str:
    """Feedback with negated clauses removed ("should X, not Y" -> "should X").

    The feedback encoder is a bag of words, which cannot tell "X, not Y" from "Y, not X"; the
    supervisor's directive is what steers the policy.
    """
    return _NEGATED.sub("", feedback or "")


def hash_words(texts: list[str], buckets: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Texts -> (flat bucket ids, offsets) for `nn.EmbeddingBag` (empty text -> bucket 0)."""
    ids: list[int] = []
    offsets: list[int] = []
    for t in texts:
        offsets.append(len(ids))
        words = _WORD.findall((t or "").lower())
        ids += [1 + zlib.crc32(w.encode()) % (buckets - 1) for w in words] or [0]
    return torch.tensor(ids, dtype=torch.long), torch.tensor(offsets, dtype=torch.long)


class CameraEncoder(nn.Module):
    """Small conv net -> spatial-softmax keypoints + global average pool."""

    def __init__(self, c: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(3, c // 2, 5, 2, 2), nn.ReLU(),
            nn.Conv2d(c // 2, c, 3, 2, 1), nn.ReLU(),
            nn.Conv2d(c, c, 3, 2, 1), nn.ReLU(),
            nn.Conv2d(c, c, 3, 1, 1),
        )  # fmt: skip
        self.out_dim: int = 3 * c

    def forward(self, x: torch.Tensor, film: torch.Tensor | None = None) -> torch.Tensor:
        f = self.net[:-1](x)
        if film is not None:  # instruction FiLM: which object the keypoints should find
            gamma, beta = film.unsqueeze(-1).unsqueeze(-1).chunk(2, dim=1)
            f = f * (1 + gamma) + beta
        f = self.net[-1](f)
        b, c, h, w = f.shape
        attn = F.softmax(f.flatten(2), dim=-1).view(b, c, h, w)
        ys = torch.linspace(-1, 1, h, device=x.device)
        xs = torch.linspace(-1, 1, w, device=x.device)
        kx = (attn.sum(2) * xs).sum(-1)
        ky = (attn.sum(3) * ys).sum(-1)
        return torch.cat([kx, ky, F.relu(f).mean((2, 3))], dim=1)


def _mlp(i: int, h: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(i, h), nn.ReLU(), nn.Linear(h, o))


class ReasoningVLA(nn.Module):
    """The model. `vocab` fixes the categorical reasoning heads' label sets."""

    def __init__(self, config: ReasoningVLAConfig, vocab: Vocab) -> None:
        super().__init__()
        self.config, self.vocab = config, vocab
        c, e, hd = config, config.emb, config.hidden
        self.cams = nn.ModuleList([CameraEncoder(c.channels) for _ in range(2)])
        self.instr = nn.EmbeddingBag(c.text_buckets, c.text_dim, mode="mean")
        self.feedback = nn.EmbeddingBag(c.text_buckets, c.text_dim, mode="mean")
        self.state = nn.Linear(8, 32)
        self.film = nn.Linear(c.text_dim, 2 * 2 * c.channels) if c.film else None
        cam_dim = 3 * c.channels  # CameraEncoder.out_dim
        self.trunk = _mlp(2 * cam_dim + 32 + 2 * c.text_dim, hd, hd)
        self.emb = nn.ModuleDict({f: nn.Embedding(len(vocab.fields[f]), e) for f in REASONING_FIELDS})
        self.heads = nn.ModuleDict(
            {
                "plan": nn.Linear(hd, len(vocab.fields["plan"])),
                "subtask": nn.Linear(hd + e, len(vocab.fields["subtask"])),
                "subtask_reasoning": nn.Linear(hd + e, len(vocab.fields["subtask_reasoning"])),
                "move": nn.Linear(hd + 2 * e, len(vocab.fields["move"])),
            }
        )
        npts = 2 * c.n_points
        self.points = _mlp(hd + 2 * e, hd, npts * c.coord_bins)
        self.boxes = nn.Linear(hd, len(vocab.objects) * (1 + 4 * c.coord_bins))
        self.obs_proj = nn.Linear(hd, c.obs_bottleneck)
        self.point_feat = nn.Linear(2 * npts - 2, 32)
        self.action = _mlp(c.obs_bottleneck + 3 * e + 32, hd, c.action_dim * c.action_bins)
        self.subtask_mask: torch.Tensor
        self.register_buffer("subtask_mask", plan_subtask_mask(vocab) if c.plan_mask else torch.empty(0), persistent=False)
        self.state_mean: torch.Tensor
        self.state_std: torch.Tensor
        self.register_buffer("state_mean", torch.tensor(c.state_mean))
        self.register_buffer("state_std", torch.tensor(c.state_std))

    # ---------------------------------------------------------------- encoding

    @property
    def feature_dim(self) -> int:
        """Width of `encode`'s features: `hidden`, twice that when some heads read text-free features."""
        return self.config.hidden * (1 if self.config.text_scope == "all" else 2)

    def encode(self, agentview: torch.Tensor, wrist: torch.Tensor, state: torch.Tensor,
               instructions: list[str], feedback: list[str]) -> torch.Tensor:
        """uint8 (B, S, S, 3) images, (B, 8) state, texts -> features h (B, feature_dim).

        `text_scope` says which heads read the instruction and feedback: `all` (one feature vector
        for every head); `reasoning` (the features are [h_text, h_plain], h_plain the same trunk
        over the scene and state with no text: no instruction FiLM, zero text embeddings; the
        action head reads h_plain, so the task reaches the action through the trace alone);
        `plan` (only the plan head reads h_text: every other head and the action read h_plain
        and the fields before them, so the plan carries the whole task).
        """
        ii, io = hash_words(instructions, self.config.text_buckets)
        fi, fo = hash_words([directive(f) for f in feedback], self.config.text_buckets)
        instr = self.instr(ii, io)
        films = self.film(instr).chunk(2, dim=1) if self.film is not None else (None, None)
        imgs = [img.permute(0, 3, 1, 2).float() / 127.5 - 1.0 for img in (agentview, wrist)]
        feats = [cam(img, film) for cam, img, film in zip(self.cams, imgs, films, strict=True)]
        s = self.state((state - self.state_mean) / self.state_std)
        fb = self.feedback(fi, fo)
        h = F.relu(self.trunk(torch.cat([*feats, s, instr, fb], dim=1)))
        if self.config.text_scope == "all":
            return h
        plain = feats if self.film is None else [cam(img, None) for cam, img in zip(self.cams, imgs, strict=True)]
        none = torch.zeros_like(instr)
        return torch.cat([h, F.relu(self.trunk(torch.cat([*plain, s, none, none], dim=1)))], dim=1)

    def _text_features(self, h: torch.Tensor, head: str) -> torch.Tensor:
        """The part of `h` that head `head` (a reasoning field or `action`) reads."""
        scope = self.config.text_scope
        if scope == "all":
            return h
        reads_text = head == "plan" or (scope == "reasoning" and head != "action")
        return h[:, : self.config.hidden] if reads_text else h[:, self.config.hidden :]

    # ---------------------------------------------------------------- reasoning

    def head(self, f: str, h: torch.Tensor, r: dict[str, torch.Tensor]) -> torch.Tensor:
        """Logits of reasoning head `f` given features and the fields it is conditioned on."""
        E, c = self.emb, self.config
        h = self._text_features(h, f)
        if f == "plan":
            return self.heads["plan"](h)
        if f == "subtask":
            logits = self.heads["subtask"](torch.cat([h, E["plan"](r["plan"])], 1))
            if self.subtask_mask.numel():  # the subtask is a step of the plan (or done)
                logits = logits.masked_fill(~self.subtask_mask[r["plan"]], -1e4)
            return logits
        if f == "subtask_reasoning":
            return self.heads["subtask_reasoning"](torch.cat([h, E["subtask"](r["subtask"])], 1))
        if f == "move":
            return self.heads["move"](torch.cat([h, E["subtask"](r["subtask"]), E["subtask_reasoning"](r["subtask_reasoning"])], 1))
        if f == "points":
            z = self.points(torch.cat([h, E["subtask"](r["subtask"]), E["move"](r["move"])], 1))
            return z.view(len(h), 2 * c.n_points, c.coord_bins)
        if f == "boxes":
            return self.boxes(h).view(len(h), len(self.vocab.objects), 1 + 4 * c.coord_bins)
        raise KeyError(f)

    def reasoning_logits(self, h: torch.Tensor, r: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Teacher-forced logits of every reasoning head given the conditioning fields in `r`."""
        return {f: self.head(f, h, r) for f in (*REASONING_FIELDS, "points", "boxes")}

    @torch.no_grad()
    def sample_reasoning(self, h: torch.Tensor, temperature: float, generator: torch.Generator,
                         fixed: Mapping[str, int] | None = None) -> dict[str, torch.Tensor]:
        """Samples one trace per row of `h`, field by field (temperature 0 = argmax).

        `fixed` maps reasoning fields (`subtask`, `move`, ...) to label indices that are set rather
        than sampled; the fields after them are sampled conditioned on them, and with a fixed
        subtask the plan is drawn among the plans that contain it.
        """
        fixed = fixed or {}
        r: dict[str, torch.Tensor] = {}
        for f in ("plan", "subtask", "subtask_reasoning", "move", "points"):
            if f in fixed:
                r[f] = torch.full((len(h),), int(fixed[f]), dtype=torch.long, device=h.device)
                continue
            logits = self.head(f, h, r)
            if f == "plan" and "subtask" in fixed and self.subtask_mask.numel():
                allowed = self.subtask_mask[:, int(fixed["subtask"])].clone()
                allowed[0] = not allowed[1:].any()  # the unknown plan only if no known plan has it
                logits = logits.masked_fill(~allowed, -1e4)
            r[f] = sample(logits, temperature, generator)
        box = self.head("boxes", h, r)
        r["box_present"] = (box[..., 0] > 0).long()
        r["boxes"] = sample(box[..., 1:].reshape(*box.shape[:2], 4, -1), temperature, generator)
        return r

    # ---------------------------------------------------------------- actions

    def action_logits(self, h: torch.Tensor, r: dict[str, torch.Tensor]) -> torch.Tensor:
        """(B, action_dim, action_bins) logits given features and one trace per row."""
        return self.action(self.action_inputs(h, r)).view(len(h), self.config.action_dim, self.config.action_bins)

    def action_inputs(self, h: torch.Tensor, r: dict[str, torch.Tensor]) -> torch.Tensor:
        """The action head's input (B, obs_bottleneck + 3 emb + 32): observation bottleneck and the
        embedded trace (subtask, subtask reasoning, move, gripper points). A chunk head
        (`etts.models.chunk_head`) is conditioned on the same vector."""
        E = self.emb
        pts = r["points"].float() / self.config.coord_bins
        deltas = (pts.view(len(h), -1, 2)[:, 1:] - pts.view(len(h), -1, 2)[:, :1]).flatten(1) * 4.0
        return torch.cat(
            [
                self.obs_proj(self._text_features(h, "action")),
                E["subtask"](r["subtask"]),
                E["subtask_reasoning"](r["subtask_reasoning"]),
                E["move"](r["move"]),
                F.relu(self.point_feat(torch.cat([pts, deltas], 1))),
            ],
            1,
        )

    def bins_to_actions(self, bins: torch.Tensor) -> torch.Tensor:
        """Bin indices -> actions in [-1, 1] (bin centres)."""
        return (bins.float() + 0.5) / self.config.action_bins * 2.0 - 1.0

    def actions_to_bins(self, actions: torch.Tensor) -> torch.Tensor:
        """Actions in [-1, 1] -> bin indices."""
        b = ((actions.clamp(-1, 1) + 1.0) / 2.0 * self.config.action_bins).long()
        return b.clamp(0, self.config.action_bins - 1)

    def expected_action(self, logits: torch.Tensor) -> torch.Tensor:
        """Mean action under the bin distribution (for MSE evaluation)."""
        centres = self.bins_to_actions(torch.arange(self.config.action_bins))
        return (F.softmax(logits, -1) * centres).sum(-1)

    def meta(self) -> dict[str, Any]:
        """JSON-serialisable description (config + vocab) for checkpoints."""
        return {"config": asdict(self.config), "vocab": self.vocab.to_dict()}


def plan_subtask_mask(vocab: Vocab) -> torch.Tensor:
    """(plans, subtasks) bool: which subtask strings are steps of which plan (`done` always; an
    unknown plan allows every subtask)."""
    plans, subtasks = vocab.fields["plan"], vocab.fields["subtask"]
    mask = torch.zeros(len(plans), len(subtasks), dtype=torch.bool)
    for i, plan in enumerate(plans):
        steps = {x.strip() for x in plan.split(",")}
        for j, sub in enumerate(subtasks):
            mask[i, j] = i == 0 or sub == "done" or sub in steps
    return mask


def sample(logits: torch.Tensor, temperature: float, generator: torch.Generator) -> torch.Tensor:
    """Categorical samples over the last axis (argmax at temperature 0)."""
    if temperature <= 0:
        return logits.argmax(-1)
    probs = F.softmax(logits / temperature, -1)
    flat = probs.reshape(-1, probs.shape[-1])
    return torch.multinomial(flat, 1, generator=generator).view(probs.shape[:-1])
