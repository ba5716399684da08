"""Straight Cartesian grasp-frame moves (approach, lift, retreat) tracked with mink."""

from __future__ import annotations

import numpy as np

from planner.motion.keyconfig import POS_TOL, ROT_TOL, IKRefiner


class CartesianError(RuntimeError):
    """The straight move could not be tracked."""


def line_poses(T0: np.ndarray, T1: np.ndarray, step: float = 0.005) -> list[np.ndarray]:
    """Poses from T0 to T1: position on the line every <= step [m], orientation of T0
    interpolated to T1 about the fixed axis (here they are equal for approach moves)."""
    d = np.linalg.norm(T1[:3, 3] - T0[:3, 3])
    n = max(1, int(np.ceil(d / step)))
    out = []
    from scipy.spatial.transform import Rotation, Slerp

    slerp = Slerp([0, 1], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    for s in np.linspace(0, 1, n + 1):
        T = np.eye(4)
        T[:3, :3] = slerp(s).as_matrix()
        T[:3, 3] = T0[:3, 3] + s * (T1[:3, 3] - T0[:3, 3])
        out.append(T)
    return out


def track_line(
    refiner: IKRefiner,
    qpos_context: np.ndarray,
    q0: np.ndarray,
    T0: np.ndarray,
    T1: np.ndarray,
    name: str,
    step: float = 0.005,
    max_joint_step: float = 0.1,
) -> np.ndarray:
    """Joint waypoints (N, 6) tracking the line T0 -> T1, starting at q0 (which reaches T0)."""
    qpos = qpos_context.copy()
    ix = refiner.ix
    q = np.asarray(q0, float).copy()
    W = [q.copy()]
    for T in line_poses(T0, T1, step)[1:]:
        qpos[ix.qpos] = q
        q_new, perr, rerr, _ = refiner.refine(qpos, T, iters=30)
        if perr > POS_TOL or rerr > ROT_TOL:
            raise CartesianError(f"segment '{name}': tracking lost ({perr * 1000:.1f} mm)")
        if np.abs(q_new - q).max() > max_joint_step:
            raise CartesianError(f"segment '{name}': joint jump near a singularity")
        q = q_new
        W.append(q.copy())
    return np.asarray(W)
