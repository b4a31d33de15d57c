"""LoRA for the reward-model backbone: peft when installed, else a small in-house version.

Both inject adapters into the model in place (the model object and its forward are unchanged)
and `merge()` folds them back into plain linear layers, so a checkpoint is a standard folder.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

DEFAULT_TARGETS = ("q_proj", "k_proj", "v_proj", "o_proj")


class LoRALinear(nn.Module):
    """y = base(x) + (alpha / r) * B(A(x)), base frozen, B initialised at zero."""

    def __init__(self, base: nn.Linear, rank: int, alpha: float) -> None:
        super().__init__()
        self.base = base
        self.scale = alpha / rank
        self.lora_a = nn.Linear(base.in_features, rank, bias=False, device=base.weight.device, dtype=base.weight.dtype)
        self.lora_b = nn.Linear(rank, base.out_features, bias=False, device=base.weight.device, dtype=base.weight.dtype)
        nn.init.kaiming_uniform_(self.lora_a.weight, a=math.sqrt(5))
        nn.init.zeros_(self.lora_b.weight)
        base.weight.requires_grad_(False)
        if base.bias is not None:
            base.bias.requires_grad_(False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.base(x) + self.lora_b(self.lora_a(x)) * self.scale

    def merged(self) -> nn.Linear:
        with torch.no_grad():
            self.base.weight += (self.lora_b.weight @ self.lora_a.weight) * self.scale
        return self.base


class LoRAHandle:
    """Adapters injected into `model`; `parameters()` are the trainable ones, `merge()` folds them."""

    def __init__(self, model: nn.Module, impl: str, peft_model: Any = None) -> None:
        self.model = model
        self.impl = impl
        self._peft = peft_model

    def parameters(self) -> list[nn.Parameter]:
        return [p for n, p in self.model.named_parameters() if "lora_" in n and p.requires_grad]

    def merge(self) -> nn.Module:
        """Folds adapters into the base weights (in place) and returns the plain model."""
        if self.impl == "peft":
            return self._peft.merge_and_unload()
        return fold_adapters(self.model)


def fold_adapters(model: nn.Module) -> nn.Module:
    """Replaces every adapted linear (in-house or peft) by its merged base layer, in place."""
    tuner_types: tuple[type, ...] = ()
    try:
        from peft.tuners.tuners_utils import BaseTunerLayer

        tuner_types = (BaseTunerLayer,)
    except ImportError:
        pass
    for module in list(model.modules()):
        for name, child in list(module.named_children()):
            if isinstance(child, LoRALinear):
                setattr(module, name, child.merged())
            elif tuner_types and isinstance(child, tuner_types):
                tuner: Any = child
                tuner.merge()
                setattr(module, name, tuner.get_base_layer())
    return model


def _freeze(model: nn.Module) -> None:
    for p in model.parameters():
        p.requires_grad_(False)


def apply_lora(
    model: nn.Module, rank: int = 8, alpha: float = 16.0, targets: Sequence[str] = DEFAULT_TARGETS,
    impl: str = "auto", scope: str = "language_model",
) -> LoRAHandle:
    """Freezes `model` and injects LoRA into the `targets` linears under `scope` (text decoder).

    Args:
        impl: `peft`, `inhouse` or `auto` (peft when importable).
    """
    _freeze(model)
    if impl in ("auto", "peft"):
        try:
            from peft import LoraConfig, get_peft_model
        except ImportError:
            if impl == "peft":
                raise ImportError("LoRA with impl=peft needs `pip install peft`") from None
        else:
            pattern = rf".*{scope}.*\.({'|'.join(targets)})$"
            cfg = LoraConfig(r=rank, lora_alpha=alpha,  # type: ignore[arg-type]
                              target_modules=pattern, lora_dropout=0.0, bias="none")
            return LoRAHandle(model, "peft", get_peft_model(model, cfg))
    count = 0
    for name, module in list(model.named_modules()):
        if scope not in name:
            continue
        for child_name, child in list(module.named_children()):
            if child_name in targets and isinstance(child, nn.Linear):
                setattr(module, child_name, LoRALinear(child, rank, alpha))
                count += 1
    if not count:
        raise ValueError(f"no linear layers named {list(targets)} under {scope!r} to adapt")
    return LoRAHandle(model, "inhouse")
