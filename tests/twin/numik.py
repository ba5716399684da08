"""Damped least-squares IK on the twin's own model (for scripted moves and tests).

The planner has exact analytic IK and mink; this is the twin's self-contained tool to
place a gripper at a pose in its own (possibly calibrated) model.
"""

from __future__ import annotations

import mujoco
import numpy as np

from twin.poses import rot_err


def solve_site_ik(
    model: mujoco.MjModel,
    site: int,
    qpos_adr: np.ndarray,
    dof_adr: np.ndarray,
    T_world_target: np.ndarray,
    qpos0: np.ndarray,
    iters: int = 200,
    tol: float = 1e-9,
    damping: float = 1e-3,
) -> tuple[np.ndarray, float]:
    """Joint values (6,) putting `site` at T_world_target, starting from qpos0 (nq,).

    Returns (q, residual) with residual = |position err| [m] + |rotation err| [rad].
    """
    d = mujoco.MjData(model)
    d.qpos[:] = qpos0
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    lo, hi = model.jnt_range[model.dof_jntid[dof_adr]].T
    res = np.inf
    for _ in range(iters):
        mujoco.mj_kinematics(model, d)
        mujoco.mj_comPos(model, d)
        R = d.site_xmat[site].reshape(3, 3)
        e = np.concatenate(
            [T_world_target[:3, 3] - d.site_xpos[site], rot_err(T_world_target[:3, :3], R)]
        )
        res = float(np.linalg.norm(e[:3]) + np.linalg.norm(e[3:]))
        if res < tol:
            break
        mujoco.mj_jacSite(model, d, jp, jr, site)
        J = np.vstack([jp, jr])[:, dof_adr]
        dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(6), e)
        d.qpos[qpos_adr] = np.clip(d.qpos[qpos_adr] + dq, lo, hi)
    return d.qpos[qpos_adr].copy(), res
