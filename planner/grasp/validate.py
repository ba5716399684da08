"""Input checks shared by the public API."""

from __future__ import annotations

import numpy as np
import torch

MIN_POINTS = 64


def check_cloud(P) -> np.ndarray:
    """P (N, 3) object-frame cloud [m] -> float32 array; ValueError if unusable."""
    if isinstance(P, torch.Tensor):
        P = P.detach().cpu().numpy()
    P = np.asarray(P, dtype=np.float32)
    if P.ndim != 2 or P.shape[-1] != 3:
        raise ValueError(f"point cloud must have shape (N, 3), got {tuple(P.shape)}")
    if len(P) == 0:
        raise ValueError("point cloud is empty: need at least 64 points (N, 3) in metres")
    if not np.isfinite(P).all():
        raise ValueError(f"point cloud has {int((~np.isfinite(P)).any(1).sum())} NaN/inf points")
    if len(P) < MIN_POINTS:
        raise ValueError(f"point cloud has {len(P)} points: need at least {MIN_POINTS}")
    return P


def check_poses(T) -> np.ndarray:
    """T (B, 4, 4) or (4, 4) -> float32 (B, 4, 4); ValueError if unusable."""
    if isinstance(T, torch.Tensor):
        T = T.detach().cpu().numpy()
    T = np.asarray(T, dtype=np.float32)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"grasps must be 4x4 poses (B, 4, 4), got {tuple(T.shape)}")
    T = T.reshape(-1, 4, 4)
    if not np.isfinite(T).all():
        raise ValueError("grasp poses contain NaN/inf")
    return T
