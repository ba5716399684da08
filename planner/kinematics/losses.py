"""SubnetIK training loss: branch angles, FK pose error, validity and reachability."""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from planner.kinematics.fk import fk_dh_torch
from planner.kinematics.pose import pose_errors

#: weight of hypotheses whose target is a closest-reachable configuration (not exact IK)
INVALID_WEIGHT = 0.3
#: |sin q5| below which the q4 / q6 angle targets fade out (they are ill-defined at the wrist
#: singularity; the FK term still supervises them)
WRIST_FADE = 0.05


class LossTerms(NamedTuple):
    total: torch.Tensor
    angle: torch.Tensor
    fk: torch.Tensor
    bce: torch.Tensor


def subnet_loss(
    cs, valid_logit, reach_logit, theta_t, T_t, ok, reach, w_fk: float = 1.0, angle: str = "l1"
):
    """cs (B, 8, 6, 2), logits (B, 8) / (B,), targets theta_t (B, 8, 6), T_t (B, 8, 4, 4).

    angle "l1": 20 * chord distance (robust: hard, ill-posed targets do not dominate);
    "l2": 1000 * squared chord distance.
    """
    norm = torch.linalg.vector_norm(cs, dim=-1, keepdim=True)
    u = cs / norm.clamp_min(1e-6)
    ut = torch.stack([torch.cos(theta_t), torch.sin(theta_t)], dim=-1)
    w = torch.where(ok, 1.0, INVALID_WEIGHT)  # (B, 8)
    wj = torch.ones_like(theta_t)
    fade = (torch.sin(theta_t[..., 4]).abs() / WRIST_FADE).clamp(max=1.0)
    wj = torch.stack([wj[..., 0], wj[..., 1], wj[..., 2], fade, wj[..., 4], fade], dim=-1)
    chord2 = (u - ut).square().sum(-1)
    per = torch.sqrt(chord2 + 1e-12) if angle == "l1" else chord2
    angle_term = (w * (per * wj).sum(-1)).mean()
    theta = torch.atan2(cs[..., 1], cs[..., 0])
    dp, dr = pose_errors(fk_dh_torch(theta), T_t)
    fk = (w * (dp / 0.01 + dr / 0.02)).mean()
    bce = F.binary_cross_entropy_with_logits(valid_logit, ok.float()) + (
        F.binary_cross_entropy_with_logits(reach_logit, reach.float())
    )
    reg = (norm - 1).square().mean()
    total = (20.0 if angle == "l1" else 1000.0) * angle_term + w_fk * fk + 0.1 * bce + 0.1 * reg
    return LossTerms(total, angle_term, fk, bce)
