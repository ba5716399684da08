"""Straight Cartesian grasp-frame moves (approach, lift, retreat) tracked with mink."""

from __future__ import annotations

import numpy as np

from planner.motion.keyconfig import POS_TOL, ROT_TOL, IKRefiner


class CartesianError(RuntimeError):
    """The straight move could not be tracked; `partial` holds the joint waypoints tracked
    before it failed (from the start)."""

    def __init__(self, msg: str, partial: np.ndarray | None = None):
        super().__init__(msg)
        self.partial = partial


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


def line_pose(T0: np.ndarray, T1: np.ndarray, s: float) -> np.ndarray:
    """The pose a fraction s in [0, 1] along the line T0 -> T1 (as line_poses)."""
    from scipy.spatial.transform import Rotation, Slerp

    slerp = Slerp([0, 1], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    T = np.eye(4)
    T[:3, :3] = slerp(s).as_matrix()
    T[:3, 3] = T0[:3, 3] + s * (T1[:3, 3] - T0[:3, 3])
    return T


def track_line(
    refiner: IKRefiner,
    qpos_context: np.ndarray,
    q0: np.ndarray,
    T0: np.ndarray,
    T1: np.ndarray,
    name: str,
    step: float = 0.005,
    max_joint_step: float = 0.1,
    max_halvings: int = 6,
) -> np.ndarray:
    """Joint waypoints (N, 6) tracking the line T0 -> T1, starting at q0 (which reaches T0).

    Poses every `step` [m]; where one step moves a joint by more than `max_joint_step`
    [rad] (near a wrist or elbow singularity the joints turn fast for a small tool move),
    the step is halved, up to `max_halvings` times: a continuous joint path shrinks with the
    step and is kept (denser there; the timing slows the tool to the joint limits), a jump
    to another IK branch does not, and raises CartesianError. A step that does not converge
    (the site stalls short of the line) is halved at most twice: that does not shrink."""
    qpos = qpos_context.copy()
    ix = refiner.ix
    d = np.linalg.norm(T1[:3, 3] - T0[:3, 3])
    n = max(1, int(np.ceil(d / step)))
    W = [np.asarray(q0, float).copy()]

    from scipy.spatial.transform import Rotation, Slerp

    slerp = Slerp([0, 1], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))

    def pose(s):
        T = np.eye(4)
        T[:3, :3] = slerp(s).as_matrix()
        T[:3, 3] = T0[:3, 3] + s * (T1[:3, 3] - T0[:3, 3])
        return T

    def reach(q, s):
        qpos[ix.qpos] = q
        T = pose(s)
        q_new, perr, rerr, _ = refiner.refine(qpos, T, iters=30)
        if perr > POS_TOL or rerr > ROT_TOL:  # slow convergence (near a limit): more steps
            qpos[ix.qpos] = q_new
            q_new, perr, rerr, _ = refiner.refine(qpos, T, iters=60)
        return q_new, perr <= POS_TOL and rerr <= ROT_TOL, perr

    def advance(q, s_a, s_b, depth):
        q_new, ok, perr = reach(q, s_b)
        jump = np.abs(q_new - q).max()
        if ok and jump <= max_joint_step:
            W.append(q_new.copy())
            return q_new
        if depth >= max_halvings or (not ok and depth >= 2):  # a stall does not shrink
            why = (
                f"tracking lost ({perr * 1000:.1f} mm)"
                if not ok
                else "joint jump near a singularity"
            )
            raise CartesianError(f"segment '{name}': {why}", np.asarray(W))
        mid = 0.5 * (s_a + s_b)
        return advance(advance(q, s_a, mid, depth + 1), mid, s_b, depth + 1)

    q = W[0]
    for k in range(1, n + 1):
        q = advance(q, (k - 1) / n, k / n, 0)
    return np.asarray(W)
