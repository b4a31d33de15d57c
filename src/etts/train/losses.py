"""The graded Bradley-Terry loss of the action verifier (RoboMonkey's form of the paper's
"modified Bradley-Terry objective")."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def graded_bt_loss(
    r_w: torch.Tensor, r_l: torch.Tensor, e_w: torch.Tensor, e_l: torch.Tensor, alpha: float = 1.0
) -> torch.Tensor:
    """Mean of -log σ((r_w - r_l) - α(|e_w - e_l| - |r_w - r_l|)^2).

    Args:
        r_w: rewards of the preferred (lower-error) actions.
        r_l: rewards of the other actions.
        e_w: errors of the preferred actions.
        e_l: errors of the other actions.
        alpha: weight of the term asking the reward gap to match the error gap (0: plain BT).
    """
    gap = r_w - r_l
    margin = (torch.abs(e_w - e_l) - torch.abs(gap)) ** 2
    return -F.logsigmoid(gap - alpha * margin).mean()
