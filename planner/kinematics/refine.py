"""FK refinement: damped Gauss-Newton (Levenberg-Marquardt) steps through the torch FK.

Minimises |p* - p(q)|^2 + (rot_weight * e_rot)^2 over q for each row, with the geometric
Jacobian of the DH chain. Batched over any leading dims, no Python loop over the batch, and
differentiable end to end (torch.linalg.solve), so refined joints keep gradients w.r.t. the
target pose.
"""

from __future__ import annotations

import torch

from planner.kinematics.fk import fk_dh_frames_torch
from planner.kinematics.pose import rot_error_vec

#: weight of the orientation error against the position error [m/rad]
ROT_WEIGHT = 0.1


def residual_and_jacobian(q: torch.Tensor, T_target: torch.Tensor, rot_weight: float):
    """Weighted residual e (..., 6) = [p* - p, w * e_rot] and geometric Jacobian J (..., 6, 6)."""
    frames = fk_dh_frames_torch(q)
    T = frames[-1]
    p = T[..., :3, 3]
    e = torch.cat(
        [
            T_target[..., :3, 3] - p,
            rot_weight * rot_error_vec(T[..., :3, :3], T_target[..., :3, :3]),
        ],
        dim=-1,
    )
    z = torch.stack([f[..., :3, 2] for f in frames[:6]], dim=-1)  # (..., 3, 6)
    o = torch.stack([f[..., :3, 3] for f in frames[:6]], dim=-1)
    Jp = torch.linalg.cross(z, p.unsqueeze(-1) - o, dim=-2)
    J = torch.cat([Jp, rot_weight * z], dim=-2)
    return e, J


def fk_refine(
    q: torch.Tensor,
    T_base_flange: torch.Tensor,
    steps: int = 3,
    damping: float = 1e-4,
    rot_weight: float = ROT_WEIGHT,
    max_step: float = 0.5,
) -> torch.Tensor:
    """Refine joints q (..., 6) [rad] toward flange poses T_base_flange (..., 4, 4).

    Each step: dq = (J^T J + damping * I)^-1 J^T e, each joint step clipped to +-max_step [rad].
    For unreachable targets it converges to the weighted least-squares closest pose.
    """
    eye = torch.eye(6, dtype=q.dtype, device=q.device)
    for _ in range(steps):
        e, J = residual_and_jacobian(q, T_base_flange, rot_weight)
        Jt = J.transpose(-1, -2)
        dq = torch.linalg.solve(Jt @ J + damping * eye, (Jt @ e.unsqueeze(-1))).squeeze(-1)
        q = q + torch.clamp(dq, -max_step, max_step)
    return q
