import math

import torch

from etts.train.losses import graded_bt_loss


def test_log2_when_rewards_and_errors_equal():
    r = torch.tensor([0.3, -1.2, 5.0])
    e = torch.tensor([0.1, 0.4, 0.0])
    loss = graded_bt_loss(r, r.clone(), e, e.clone(), alpha=2.0)
    assert abs(float(loss) - math.log(2)) < 1e-7


def test_plain_bt_when_alpha_zero_and_monotone_in_margin():
    rw, rl = torch.tensor([2.0]), torch.tensor([0.5])
    e = torch.tensor([0.0])
    assert abs(float(graded_bt_loss(rw, rl, e, e + 1, alpha=0.0)) - math.log1p(math.exp(-1.5))) < 1e-6
    gaps = [float(graded_bt_loss(torch.tensor([g]), torch.tensor([0.0]), e, e, 0.0)) for g in (-1, 0, 1, 2)]
    assert gaps == sorted(gaps, reverse=True)


def test_graded_term_matches_reward_gap_to_error_gap():
    # When |r_w - r_l| equals |e_w - e_l| the penalty vanishes; a larger mismatch costs more.
    e_w, e_l = torch.tensor([0.1]), torch.tensor([0.6])
    exact = graded_bt_loss(torch.tensor([0.5]), torch.tensor([0.0]), e_w, e_l, alpha=1.0)
    assert abs(float(exact) - math.log1p(math.exp(-0.5))) < 1e-6
    off = graded_bt_loss(torch.tensor([3.0]), torch.tensor([0.0]), e_w, e_l, alpha=1.0)
    expected = -torch.nn.functional.logsigmoid(torch.tensor(3.0 - (0.5 - 3.0) ** 2))
    assert abs(float(off) - float(expected)) < 1e-6


def test_gradient_pushes_winner_up():
    rw = torch.tensor([0.0], requires_grad=True)
    rl = torch.tensor([0.0], requires_grad=True)
    graded_bt_loss(rw, rl, torch.tensor([0.0]), torch.tensor([0.0]), 1.0).backward()
    assert float(rw.grad) < 0 < float(rl.grad)
