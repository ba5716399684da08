"""Wrapped-L1 smoothness cost over 8-branch key configurations (the planner's proxy)."""

from __future__ import annotations

import torch

from planner.kinematics.limits import wrap_torch


def pair_cost(q_a: torch.Tensor, q_b: torch.Tensor, mask_a=None, mask_b=None) -> torch.Tensor:
    """min over branch pairs of sum_i |wrap(q_a,i - q_b,i)|; q_a, q_b (B, K, 6) -> (B,).

    mask_a / mask_b (B, K) bool exclude hypotheses (a row with no candidate gives +inf).
    """
    d = wrap_torch(q_a[:, :, None, :] - q_b[:, None, :, :]).abs().sum(-1)  # (B, K, K)
    if mask_a is not None:
        d = d.masked_fill(~mask_a[:, :, None], float("inf"))
    if mask_b is not None:
        d = d.masked_fill(~mask_b[:, None, :], float("inf"))
    return d.flatten(1).min(dim=1).values


def smooth_cost(q_pk, q_ho, q_rg, q_pl, masks=(None, None, None, None)) -> torch.Tensor:
    """c_smooth = |dq PK->HO|_1 + |dq RG->PL|_1 (wrapped), each minimised over branches; (B,)."""
    return pair_cost(q_pk, q_ho, masks[0], masks[1]) + pair_cost(q_rg, q_pl, masks[2], masks[3])
