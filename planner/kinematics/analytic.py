"""Closed-form inverse kinematics of the UR12e (standard DH, Hawkins' UR derivation), batched.

Eight solutions per pose, indexed by a fixed branch code j = 4*s + 2*w + e with sign bits
(0 -> +1, 1 -> -1):

- s, shoulder: q1 = atan2(p05y, p05x) + pi/2 + sign_s * acos(d4 / |p05_xy|)
- w, wrist:    q5 = sign_w * acos((p06 . z1 - d4) / d6)       (z1 = [sin q1, -cos q1, 0])
- e, elbow:    q3 = sign_e * acos(c3)

so the same index is the same branch for every pose. Singular cases give finite values:
shoulder (|p05_xy| = d4) and elbow (|c3| = 1) branches coincide; at the wrist singularity
(sin q5 = 0) q4 and q6 are coupled and q6 is taken from the reference configuration.
Each angle is finally the 2*pi-equivalent within the joint range nearest to q_ref.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from planner.kinematics._validate import check_joints, check_poses
from planner.kinematics.fk import DH_A, DH_D, dh_link_np, fk_dh_np
from planner.kinematics.limits import Q_MAX, Q_MIN, nearest_in_range_np, wrap_np

#: (8, 3) signs (shoulder, wrist, elbow) of branch j = 4*s + 2*w + e
BRANCH_SIGNS = np.array(
    [[1 - 2 * ((j >> 2) & 1), 1 - 2 * ((j >> 1) & 1), 1 - 2 * (j & 1)] for j in range(8)],
    dtype=float,
)
#: tolerance on the acos / feasibility arguments before a branch is declared unreachable
ARG_TOL = 1e-9
#: residual above which a computed branch is not reported as a solution [m] and [rad]
RESIDUAL_TOL = 1e-7
#: |sin q5| (times d6 scale) under which the wrist is treated as singular
WRIST_SINGULAR_EPS = 1e-12


class AnalyticIKResult(NamedTuple):
    q: np.ndarray  #: (B, 8, 6) [rad]; rows with ok False hold the clamped-branch extension
    ok: np.ndarray  #: (B, 8) bool: branch j is an exact solution within the joint ranges


def _rigid_inv(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4)."""
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3:])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def _acos_clamped(x):
    return np.arccos(np.clip(x, -1.0, 1.0))


def ik_dh_principal(T_base_flange: np.ndarray, q6_ref: np.ndarray):
    """All 8 branches in principal angles (B, 8, 6) and feasibility (B, 8), no checks.

    Infeasible branches are computed with clamped acos arguments ("clamped extension": exact
    orientation, wrist pointed at the target with the elbow stretched), always finite.
    q6_ref (B,) is used for q6 at the wrist singularity.
    """
    T = np.asarray(T_base_flange, dtype=float)
    B = T.shape[0]
    d4, d6 = DH_D[3], DH_D[5]
    a2, a3 = DH_A[1], DH_A[2]
    R, p = T[:, :3, :3], T[:, :3, 3]
    ss, sw, se = (BRANCH_SIGNS[:, k][None, :] for k in range(3))  # (1, 8)

    # q1 from the wrist centre p05
    p05 = p - d6 * R[:, :, 2]
    r = np.hypot(p05[:, 0], p05[:, 1])
    arg1 = d4 / np.maximum(r, 1e-300)
    feas = np.broadcast_to((arg1 <= 1 + ARG_TOL)[:, None], (B, 8)).copy()
    q1 = np.arctan2(p05[:, 1], p05[:, 0])[:, None] + np.pi / 2 + ss * _acos_clamped(arg1)[:, None]
    s1, c1 = np.sin(q1), np.cos(q1)

    # q5
    arg5 = (p[:, None, 0] * s1 - p[:, None, 1] * c1 - d4) / d6
    feas &= np.abs(arg5) <= 1 + ARG_TOL
    q5 = sw * _acos_clamped(arg5)

    # q6 from z1 seen in the flange frame: z1_6 = R^T z1 = (-s5 c6, s5 s6, c5)
    zx = R[:, None, 0, 0] * s1 - R[:, None, 1, 0] * c1
    zy = R[:, None, 0, 1] * s1 - R[:, None, 1, 1] * c1
    singular = np.hypot(zx, zy) < WRIST_SINGULAR_EPS
    q6 = np.where(singular, q6_ref[:, None], np.arctan2(-sw * zy, sw * zx))

    # planar 3R chain (q2, q3, q4) from T14 = T01^-1 T06 T56^-1 T45^-1
    T14 = (
        _rigid_inv(dh_link_np(q1, 0))
        @ T[:, None]
        @ _rigid_inv(dh_link_np(q5, 4) @ dh_link_np(q6, 5))
    )
    p13 = T14[..., :3, :3] @ np.array([0.0, -d4, 0.0]) + T14[..., :3, 3]
    n13 = np.linalg.norm(p13[..., :2], axis=-1)
    c3 = (n13**2 - a2**2 - a3**2) / (2 * a2 * a3)
    feas &= np.abs(c3) <= 1 + ARG_TOL
    q3 = se * _acos_clamped(c3)
    arg2 = np.clip(a3 * np.sin(q3) / np.maximum(n13, 1e-300), -1.0, 1.0)
    q2 = -np.arctan2(p13[..., 1], -p13[..., 0]) + np.arcsin(arg2)
    T13 = dh_link_np(q2, 1) @ dh_link_np(q3, 2)
    T34 = _rigid_inv(T13) @ T14
    q4 = np.arctan2(T34[..., 1, 0], T34[..., 0, 0])
    q = np.stack([q1, q2, q3, q4, q5, q6], axis=-1)
    return wrap_np(q), feas


def pose_residual_np(T_a: np.ndarray, T_b: np.ndarray):
    """Position error [m] and rotation angle error [rad] between poses (..., 4, 4)."""
    dp = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    Rd = np.swapaxes(T_a[..., :3, :3], -1, -2) @ T_b[..., :3, :3]
    cos = np.clip((np.trace(Rd, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    v = np.stack(
        [
            Rd[..., 2, 1] - Rd[..., 1, 2],
            Rd[..., 0, 2] - Rd[..., 2, 0],
            Rd[..., 1, 0] - Rd[..., 0, 1],
        ],
        axis=-1,
    )
    sin = np.linalg.norm(v, axis=-1) / 2
    return dp, np.arctan2(sin, cos)


def ik_analytic(T_base_flange, q_ref=None) -> AnalyticIKResult:
    """Analytic IK of flange poses T_base_flange (B, 4, 4) in the DH base frame.

    q_ref (B, 6) [rad] (default zeros): each returned angle is the 2*pi-equivalent within the
    joint ranges nearest to it, and it supplies q6 at the wrist singularity.
    Returns AnalyticIKResult(q (B, 8, 6), ok (B, 8)); branch j as in the module docstring.
    """
    check_poses(T_base_flange, "T_base_flange")
    T = np.asarray(T_base_flange, dtype=float)
    B = T.shape[0]
    if q_ref is None:
        q_ref = np.zeros((B, 6))
    check_joints(q_ref, "q_ref", batch=B)
    q_ref = np.asarray(q_ref, dtype=float)
    theta, feas = ik_dh_principal(T, q_ref[:, 5])
    q = nearest_in_range_np(theta, q_ref[:, None, :])
    # safety net: an exact solution reproduces the pose entry by entry (rotation and [m])
    residual = np.abs(fk_dh_np(q)[..., :3, :] - T[:, None, :3, :]).max(axis=(-1, -2))
    in_range = ((q >= Q_MIN) & (q <= Q_MAX)).all(axis=-1)
    ok = feas & in_range & (residual < RESIDUAL_TOL)
    return AnalyticIKResult(q=q, ok=ok)


class AnalyticIK:
    """Analytic IK of the mounted arm: poses of the grasp frame in the arm's DH base frame.

    T_flange_grasp (4, 4): the grasp frame in the flange frame (identity when None).
    """

    def __init__(self, T_flange_grasp=None):
        self.T_flange_grasp = np.eye(4) if T_flange_grasp is None else np.asarray(T_flange_grasp)
        self.T_grasp_flange = np.linalg.inv(self.T_flange_grasp)

    def solve(self, T_base_grasp, q_ref=None) -> AnalyticIKResult:
        """AnalyticIKResult(q (B, 8, 6), ok (B, 8)) for grasp poses T_base_grasp (B, 4, 4)."""
        check_poses(T_base_grasp, "T_base_grasp")
        return ik_analytic(np.asarray(T_base_grasp, dtype=float) @ self.T_grasp_flange, q_ref)
