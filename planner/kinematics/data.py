"""Training and benchmark data: reachable and unreachable flange poses with 8-branch targets.

Reachable poses are FK of joint vectors drawn uniformly within the joint ranges; their
targets are the analytic branches (principal angles). A branch (or a whole pose) with no
analytic solution is supervised by the closest reachable configuration of that branch:
the clamped analytic extension (exact orientation, wrist pointed at the target with the
arm stretched) refined by Levenberg-Marquardt on |dp|^2 + (0.1 m/rad * e_rot)^2 through the
FK (planner.kinematics.refine), i.e. a local minimiser of the weighted pose distance.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from planner.kinematics.analytic import ik_dh_principal, pose_residual_np
from planner.kinematics.fk import DH_D, fk_dh_np
from planner.kinematics.limits import Q_MAX, Q_MIN, wrap_np
from planner.kinematics.refine import fk_refine

#: LM steps used to find the closest reachable configuration of an infeasible branch
CLOSEST_STEPS = 15
#: [m] unreachable queries lie this far beyond the reach boundary along the ray from the shoulder
PUSH_RANGE = (0.02, 0.5)


class IKSamples(NamedTuple):
    T: np.ndarray  #: (N, 4, 4) query flange poses in the DH base frame
    q_cur: np.ndarray  #: (N, 6) [rad] current joints (the reference)
    theta: np.ndarray  #: (N, 8, 6) [rad] principal-angle target per branch
    ok: np.ndarray  #: (N, 8) bool: branch target is an exact analytic solution
    reach: np.ndarray  #: (N,) bool: the pose has at least one analytic solution


def random_joints(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 6) joint vectors uniform within the UR12e joint ranges [rad]."""
    return rng.uniform(Q_MIN, Q_MAX, size=(n, 6))


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3, 3) uniformly distributed rotations."""
    qt = rng.normal(size=(n, 4))
    w, x, y, z = (qt / np.linalg.norm(qt, axis=1, keepdims=True)).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def feasible(T: np.ndarray, q6_ref=None):
    """Per-branch exact-solution mask (N, 8) and principal angles (N, 8, 6) of flange poses."""
    q6_ref = np.zeros(len(T)) if q6_ref is None else q6_ref
    theta, feas = ik_dh_principal(T, q6_ref)
    dp, dr = pose_residual_np(fk_dh_np(theta), T[:, None])
    return feas & (dp < 1e-7) & (dr < 1e-7), theta


def closest_reachable(T: np.ndarray, theta: np.ndarray, steps: int = CLOSEST_STEPS) -> np.ndarray:
    """Refine configurations theta (N, K, 6) toward poses T (N, 4, 4); returns wrapped (N, K, 6)."""
    with torch.no_grad():
        q = fk_refine(
            torch.as_tensor(theta),
            torch.as_tensor(T).unsqueeze(1).expand(-1, theta.shape[1], -1, -1),
            steps=steps,
            damping=1e-3,
        )
    q = wrap_np(q.numpy())
    q[..., 2] = np.clip(q[..., 2], Q_MIN[2], Q_MAX[2])
    return q


def label(T: np.ndarray, q_cur: np.ndarray) -> IKSamples:
    """Analytic targets for poses T (N, 4, 4); infeasible branches get closest-reachable ones."""
    ok, theta = feasible(T, q_cur[:, 5])
    bad = ~ok
    if bad.any():
        rows = np.flatnonzero(bad.any(axis=1))
        fixed = closest_reachable(T[rows], theta[rows])
        sub = theta[rows]
        sub[bad[rows]] = fixed[bad[rows]]
        theta[rows] = sub
    return IKSamples(T=T, q_cur=q_cur, theta=theta, ok=ok, reach=ok.any(axis=1))


def reachable_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 4, 4) flange poses: FK of joint vectors uniform within the joint ranges."""
    return fk_dh_np(random_joints(rng, n))


def beyond_reach_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 4, 4) unreachable flange poses, PUSH_RANGE beyond the reach boundary.

    A reachable pose is moved along the ray from the shoulder (0, 0, d1) through its flange
    position, orientation fixed; the boundary is found by bisection, then the pose is pushed
    out by a uniform distance in PUSH_RANGE. Any pose that is still reachable is redrawn.
    """
    out = []
    while sum(len(o) for o in out) < n:
        m = n + n // 2
        T = reachable_poses(rng, m)
        shoulder = np.array([0.0, 0.0, DH_D[0]])
        u = T[:, :3, 3] - shoulder
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
        lo, hi = np.zeros(m), np.full(m, 2.0)
        for _ in range(16):  # boundary to 2 m / 2^16 = 0.03 mm
            mid = (lo + hi) / 2
            Tm = T.copy()
            Tm[:, :3, 3] += mid[:, None] * u
            reach = feasible(Tm)[0].any(axis=1)
            lo, hi = np.where(reach, mid, lo), np.where(reach, hi, mid)
        Tp = T.copy()
        Tp[:, :3, 3] += (hi + rng.uniform(*PUSH_RANGE, size=m))[:, None] * u
        keep = ~feasible(Tp)[0].any(axis=1)
        out.append(Tp[keep])
    return np.concatenate(out)[:n]


def box_unreachable_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 4, 4) unreachable poses drawn uniformly in a box around the base (any orientation)."""
    out = []
    while sum(len(o) for o in out) < n:
        m = 2 * n
        T = np.tile(np.eye(4), (m, 1, 1))
        T[:, :3, :3] = random_rotations(rng, m)
        T[:, :3, 3] = rng.uniform([-1.8, -1.8, -1.2], [1.8, 1.8, 1.8], size=(m, 3))
        out.append(T[~feasible(T)[0].any(axis=1)])
    return np.concatenate(out)[:n]


def unreachable_poses(rng: np.random.Generator, n: int, box_fraction: float = 0.3) -> np.ndarray:
    """(n, 4, 4) unreachable poses: mostly beyond reach, box_fraction from the box sampler."""
    nb = int(round(box_fraction * n))
    T = np.concatenate([beyond_reach_poses(rng, n - nb), box_unreachable_poses(rng, nb)])
    return T[rng.permutation(n)]
