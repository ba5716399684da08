"""Forward kinematics of the UR12e (standard DH), raw and mounted, in numpy and torch.

Standard DH: T_{i-1,i} = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i); the DH base frame is the MJCF
root body frame and DH frame 6 is the UR tool0 flange (MJCF site `flange`). Mounted:
T_world_grasp = T_world_base @ FK_dh(q) @ T_flange_grasp.
"""

from __future__ import annotations

import numpy as np
import torch

from twin.cell import UR12E_DH_A, UR12E_DH_ALPHA, UR12E_DH_D

DH_D = UR12E_DH_D
DH_A = UR12E_DH_A
DH_ALPHA = UR12E_DH_ALPHA


def _check_q(q, lib: str):
    if q.shape[-1:] != (6,):
        raise ValueError(f"q must have shape (..., 6), got {tuple(q.shape)}")
    finite = np.isfinite(q).all() if lib == "np" else bool(torch.isfinite(q).all())
    if not finite:
        raise ValueError("q has NaN or inf entries")


def dh_link_np(q: np.ndarray, i: int) -> np.ndarray:
    """Link transform T_{i-1,i} (..., 4, 4) of joint i (0-based) at angles q (...)."""
    c, s = np.cos(q), np.sin(q)
    ca, sa = np.cos(DH_ALPHA[i]), np.sin(DH_ALPHA[i])
    T = np.zeros(q.shape + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 2], T[..., 0, 3] = c, -s * ca, s * sa, DH_A[i] * c
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = s, c * ca, -c * sa, DH_A[i] * s
    T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = sa, ca, DH_D[i]
    T[..., 3, 3] = 1.0
    return T


def fk_dh_np(q) -> np.ndarray:
    """T_base_flange (..., 4, 4) of joint angles q (..., 6) [rad]; numpy, float64."""
    q = np.asarray(q, dtype=float)
    _check_q(q, "np")
    T = dh_link_np(q[..., 0], 0)
    for i in range(1, 6):
        T = T @ dh_link_np(q[..., i], i)
    return T


def fk_np(q, T_world_base=None, T_flange_grasp=None) -> np.ndarray:
    """Mounted FK: T_world_grasp (..., 4, 4) = T_world_base @ FK_dh(q) @ T_flange_grasp.

    q: (..., 6) [rad]; T_world_base, T_flange_grasp: (4, 4), identity when None.
    """
    T = fk_dh_np(q)
    if T_world_base is not None:
        T = np.asarray(T_world_base, dtype=float) @ T
    if T_flange_grasp is not None:
        T = T @ np.asarray(T_flange_grasp, dtype=float)
    return T


def dh_link_torch(q: torch.Tensor, i: int) -> torch.Tensor:
    """Link transform T_{i-1,i} (..., 4, 4) of joint i (0-based); differentiable in q (...)."""
    c, s = torch.cos(q), torch.sin(q)
    ca, sa = float(np.cos(DH_ALPHA[i])), float(np.sin(DH_ALPHA[i]))
    a, d = float(DH_A[i]), float(DH_D[i])
    z, o = torch.zeros_like(q), torch.ones_like(q)
    rows = [
        [c, -s * ca, s * sa, a * c],
        [s, c * ca, -c * sa, a * s],
        [z, z + sa, z + ca, z + d],
        [z, z, z, o],
    ]
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def fk_dh_frames_torch(q: torch.Tensor) -> list[torch.Tensor]:
    """DH frames T_base_i for i = 0..6 (each (..., 4, 4)); frame 0 is the base (identity)."""
    frames = [torch.eye(4, dtype=q.dtype, device=q.device).expand(q.shape[:-1] + (4, 4))]
    for i in range(6):
        frames.append(frames[-1] @ dh_link_torch(q[..., i], i))
    return frames


def fk_dh_torch(q: torch.Tensor) -> torch.Tensor:
    """T_base_flange (..., 4, 4) of q (..., 6) [rad]; torch, differentiable, dtype of q."""
    _check_q(q, "torch")
    T = dh_link_torch(q[..., 0], 0)
    for i in range(1, 6):
        T = T @ dh_link_torch(q[..., i], i)
    return T


def fk_torch(q: torch.Tensor, T_world_base=None, T_flange_grasp=None) -> torch.Tensor:
    """Mounted FK in torch: T_world_base @ FK_dh(q) @ T_flange_grasp, (..., 4, 4).

    The transforms (4, 4) may be numpy or torch; identity when None.
    """
    T = fk_dh_torch(q)
    if T_world_base is not None:
        T = torch.as_tensor(T_world_base, dtype=q.dtype, device=q.device) @ T
    if T_flange_grasp is not None:
        T = T @ torch.as_tensor(T_flange_grasp, dtype=q.dtype, device=q.device)
    return T
