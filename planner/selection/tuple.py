"""The key-pose tuple in torch: object-frame grasps to world, and g_RG = h(g_PK, g_HO, g_PL)."""

from __future__ import annotations

import torch


def inv_T(T: torch.Tensor) -> torch.Tensor:
    """Inverse of rigid transforms (..., 4, 4), differentiable."""
    R, t = T[..., :3, :3], T[..., :3, 3:]
    Rt = R.transpose(-1, -2)
    top = torch.cat([Rt, -Rt @ t], dim=-1)
    return torch.cat([top, T[..., 3:, :]], dim=-2)


def regrasp_pose(
    g_pk: torch.Tensor, g_ho: torch.Tensor, g_pl: torch.Tensor, T_init, T_target
) -> torch.Tensor:
    """g_RG = g_HO g_PK^-1 T_init T_target^-1 g_PL (all world frame, (..., 4, 4)).

    The object rides in the holding gripper with the pick grasp; the receiving gripper must
    hold it with the place grasp.
    """
    return g_ho @ inv_T(g_pk) @ T_init @ inv_T(T_target) @ g_pl


def pose_from_vec(v: torch.Tensor) -> torch.Tensor:
    """World pose (..., 4, 4) from v (..., 9) = [p (3) [m], x axis (3), z axis (3)]
    (Gram-Schmidt with the approach axis first), differentiable."""
    z = v[..., 6:9] / v[..., 6:9].norm(dim=-1, keepdim=True).clamp_min(1e-8)
    x = v[..., 3:6] - (v[..., 3:6] * z).sum(-1, keepdim=True) * z
    x = x / x.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    y = torch.cross(z, x, dim=-1)
    top = torch.cat([torch.stack([x, y, z], dim=-1), v[..., :3, None]], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def vec_from_pose(T: torch.Tensor) -> torch.Tensor:
    return torch.cat([T[..., :3, 3], T[..., :3, 0], T[..., :3, 2]], dim=-1)
