"""Grasp vector <-> pose, differentiable in torch.

x (..., 9) = [ (p - c) / s  (3),  R e_x (3),  R e_z (3) ] with p = t + tcp_offset R e_z: a
point on the approach axis of T_obj_grasp = (R, t) relative to the cloud centre c, divided by
the dataset constant s [m], then the closing (x) and approach (z) axes (the 6D rotation
representation, Zhou et al. 2019: continuous, with no wrap-around at pi as the so(3) log has).
With tcp_offset = the TCP offset (0.19 m) p is the TCP, which lies on the object, so an error
in the predicted rotation tilts the gripper about the contact instead of swinging the TCP by
0.19 m x angle; with tcp_offset = 0 p is the grasp-frame origin (GraspGen's choice).
to_pose re-orthonormalises by Gram-Schmidt with the approach axis first, so any x maps to a
valid pose.
"""

from __future__ import annotations

import torch

D = 9  #: grasp vector size


def to_pose(
    x: torch.Tensor,
    t_scale: float,
    center: torch.Tensor | None = None,
    tcp_offset: float = 0.0,
) -> torch.Tensor:
    """x (..., 9) -> T_obj_grasp (..., 4, 4); center (3,) [m] is the cloud centre c."""
    t = x[..., :3] * t_scale
    if center is not None:
        t = t + center
    z = x[..., 6:9]
    z = z / z.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    t = t - tcp_offset * z
    xa = x[..., 3:6]
    xa = xa - (xa * z).sum(-1, keepdim=True) * z
    xa = xa / xa.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    y = torch.cross(z, xa, dim=-1)
    R = torch.stack([xa, y, z], dim=-1)
    top = torch.cat([R, t[..., None]], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def from_pose(
    T: torch.Tensor,
    t_scale: float,
    center: torch.Tensor | None = None,
    tcp_offset: float = 0.0,
) -> torch.Tensor:
    """T_obj_grasp (..., 4, 4) -> x (..., 9)."""
    t = T[..., :3, 3] + tcp_offset * T[..., :3, 2]
    if center is not None:
        t = t - center
    return torch.cat([t / t_scale, T[..., :3, 0], T[..., :3, 2]], dim=-1)


def flip_about_approach(T: torch.Tensor) -> torch.Tensor:
    """The same physical grasp with the fingers swapped: T @ Rz(pi) (parallel jaw symmetry)."""
    F = torch.diag(torch.tensor([-1.0, -1.0, 1.0, 1.0], dtype=T.dtype, device=T.device))
    return T @ F
