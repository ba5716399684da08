"""Input checks shared by FK, analytic IK and SubnetIK: one clear ValueError per problem."""

from __future__ import annotations

import numpy as np
import torch

#: max |R^T R - I| entry accepted as a rotation (float32 poses from a 6D representation pass)
ORTHO_TOL = 1e-3


def _bad_rows(bad: np.ndarray) -> str:
    idx = np.flatnonzero(bad.reshape(-1))
    more = f" (and {idx.size - 5} more)" if idx.size > 5 else ""
    return ", ".join(str(i) for i in idx[:5]) + more


def check_poses(T, name: str = "T") -> None:
    """Raise ValueError unless T is a (B, 4, 4) batch of finite rigid transforms.

    Works on numpy arrays and torch tensors (checked on a detached copy, no graph).
    """
    if isinstance(T, torch.Tensor):
        T = T.detach().cpu().double().numpy()
    T = np.asarray(T)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"{name} must have shape (B, 4, 4), got {tuple(T.shape)}")
    finite = np.isfinite(T).all(axis=(1, 2))
    if not finite.all():
        raise ValueError(f"{name} has NaN or inf entries in batch rows {_bad_rows(~finite)}")
    bottom = np.abs(T[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1) > 1e-9
    if bottom.any():
        raise ValueError(f"{name} last row must be [0, 0, 0, 1] (batch rows {_bad_rows(bottom)})")
    R = T[:, :3, :3]
    err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    bad = (err > ORTHO_TOL) | (np.linalg.det(R) < 0)
    if bad.any():
        raise ValueError(
            f"{name} rotation is not orthonormal with det +1 (max |R^T R - I| = "
            f"{err.max():.3g} > {ORTHO_TOL}) in batch rows {_bad_rows(bad)}"
        )


def check_joints(q, name: str = "q", batch: int | None = None, limits=None) -> None:
    """Raise ValueError unless q is (B, 6) and finite (and within `limits` = (lo, hi) if given)."""
    if isinstance(q, torch.Tensor):
        q = q.detach().cpu().double().numpy()
    q = np.asarray(q)
    if q.ndim != 2 or q.shape[1] != 6:
        raise ValueError(f"{name} must have shape (B, 6), got {tuple(q.shape)}")
    if batch is not None and q.shape[0] != batch:
        raise ValueError(f"{name} has batch size {q.shape[0]} but the poses have {batch}")
    finite = np.isfinite(q).all(axis=1)
    if not finite.all():
        raise ValueError(f"{name} has NaN or inf entries in batch rows {_bad_rows(~finite)}")
    if limits is not None:
        lo, hi = limits
        out = ((q < lo - 1e-6) | (q > hi + 1e-6)).any(axis=1)
        if out.any():
            raise ValueError(f"{name} is outside the UR12e joint ranges in rows {_bad_rows(out)}")
