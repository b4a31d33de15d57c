"""An action-chunk head for the embedded reasoning VLA: actions t+1..t+H-1 from one observation.

The reasoning VLA predicts one action per observation. Clients that execute a chunk of H actions
per query (openpi's LIBERO loop: 5) need the rest of the chunk. `ChunkHead` predicts it from the
vector the action head sees (`ReasoningVLA.action_inputs`: the observation bottleneck and the
embedded trace), as H-1 rows of 7 x 256-bin categoricals: the same action-token space, conditioned
like the action head. It is a separate module trained with the policy frozen
(`etts train chunk-head`), so the policy's per-step outputs are untouched. Its files sit next to
the policy's weights (`chunk_head.safetensors`, `chunk_head.json`) and record a digest of the
policy weights they were trained on; loading them against other weights is refused.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torch import nn
from torch.nn import functional as F

from etts.models.reasoning_vla import ReasoningVLA, sample

WEIGHTS = "chunk_head.safetensors"
CONFIG = "chunk_head.json"
KIND = "etts.chunk_head"


@dataclass
class ChunkHeadConfig:
    """Sizes of a chunk head (JSON-serialised next to its weights).

    Attributes:
        horizon: H, the chunk length including the policy's own first action (the head predicts
            H - 1 rows).
        input_dim: width of `ReasoningVLA.action_inputs`.
        hidden: width of the head's hidden layers.
        action_dim: action dimensions.
        action_bins: bins per dimension.
        policy_digest: `weights_digest` of the policy weights the head was trained on.
    """

    horizon: int = 5
    input_dim: int = 208
    hidden: int = 96
    action_dim: int = 7
    action_bins: int = 256
    policy_digest: str = ""


class ChunkHead(nn.Module):
    """Input vector -> (B, H-1, action_dim, action_bins) logits; one shared output layer, a
    learned embedding per chunk row."""

    def __init__(self, config: ChunkHeadConfig) -> None:
        super().__init__()
        if config.horizon < 2:
            raise ValueError(f"chunk head horizon must be >= 2 (the first action is the policy's), got {config.horizon}")
        c = self.config = config
        self.inp = nn.Linear(c.input_dim, c.hidden)
        self.row = nn.Embedding(c.horizon - 1, c.hidden)
        self.mid = nn.Linear(c.hidden, c.hidden)
        self.out = nn.Linear(c.hidden, c.action_dim * c.action_bins)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        c = self.config
        x = F.relu(self.inp(z))[:, None] + self.row.weight[None]  # (B, H-1, hidden)
        y = F.relu(self.mid(F.relu(x)))
        return self.out(y).view(len(z), c.horizon - 1, c.action_dim, c.action_bins)


def for_policy(model: ReasoningVLA, horizon: int, hidden: int = 96, seed: int = 0) -> ChunkHead:
    """A fresh head sized for `model` (seeded; the global torch RNG is left as it was)."""
    dummy = {k: torch.zeros(1, dtype=torch.long) for k in ("subtask", "subtask_reasoning", "move")}
    dummy["points"] = torch.zeros(1, 2 * model.config.n_points, dtype=torch.long)
    with torch.no_grad():
        width = model.action_inputs(torch.zeros(1, model.feature_dim), dummy).shape[1]
    cfg = ChunkHeadConfig(horizon=horizon, input_dim=int(width), hidden=hidden, action_dim=model.config.action_dim,
                          action_bins=model.config.action_bins)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return ChunkHead(cfg)


def weights_digest(policy_folder: str | Path) -> str:
    """Short SHA-256 of a policy folder's `model.safetensors`."""
    data = (Path(policy_folder) / "model.safetensors").read_bytes()
    return hashlib.sha256(data).hexdigest()[:16]


def has_chunk_head(policy_folder: str | Path) -> bool:
    """True when the policy folder holds chunk-head files."""
    folder = Path(policy_folder)
    return (folder / WEIGHTS).is_file() and (folder / CONFIG).is_file()


def save_chunk_head(head: ChunkHead, policy_folder: str | Path, half: bool = False) -> Path:
    """Writes the head next to the policy weights in `policy_folder` (`half`: float16)."""
    folder = Path(policy_folder)
    cast = (lambda v: v.half()) if half else (lambda v: v)
    state = {k: cast(v.detach()).contiguous().clone() for k, v in head.state_dict().items()}
    save_file(state, str(folder / WEIGHTS))
    (folder / CONFIG).write_text(json.dumps({"model_type": KIND, **asdict(head.config)}, indent=1))
    return folder / WEIGHTS


def load_chunk_head(policy_folder: str | Path) -> ChunkHead:
    """Loads the head of a policy folder (float32, eval mode).

    Raises:
        FileNotFoundError: the folder has no chunk head.
        ValueError: the head was trained on other policy weights than the folder's.
    """
    folder = Path(policy_folder)
    if not has_chunk_head(folder):
        raise FileNotFoundError(f"{folder} has no action-chunk head ({WEIGHTS} + {CONFIG}); "
                                "train one with `etts train chunk-head --policy DIR ...`")
    meta = json.loads((folder / CONFIG).read_text())
    if meta.pop("model_type", None) != KIND:
        raise ValueError(f"{folder / CONFIG} is not a chunk-head config (model_type {KIND!r})")
    head = ChunkHead(ChunkHeadConfig(**meta))
    digest = weights_digest(folder)
    if head.config.policy_digest and head.config.policy_digest != digest:
        raise ValueError(f"the chunk head in {folder} was trained on policy weights {head.config.policy_digest}, "
                         f"the folder's are {digest}; retrain it with `etts train chunk-head`")
    head.load_state_dict({k: v.float() for k, v in load_file(str(folder / WEIGHTS)).items()})
    return head.eval()


@torch.no_grad()
def sample_rows(model: ReasoningVLA, head: ChunkHead, h: torch.Tensor, r: dict[str, torch.Tensor],
                temperature: float, generator: torch.Generator) -> torch.Tensor:
    """Actions (B, H-1, action_dim) in [-1, 1] for chunk rows 1..H-1, given features and traces."""
    bins = sample(head(model.action_inputs(h, r)), temperature, generator)
    return model.bins_to_actions(bins)
