"""Scripted grasps on the built-in tasks (known good grasps), shared by twin tests."""

from __future__ import annotations

import numpy as np

from tests.twin.numik import solve_site_ik
from twin.sim import Twin


def _frame(x, z, p):
    G = np.eye(4)
    G[:3, :3] = np.c_[x, np.cross(z, x), z]
    G[:3, 3] = p
    return G


def grasp_cup(tw: Twin) -> np.ndarray:
    """Top-down across the body near its bottom end, clear of the handle."""
    m, T = tw.model, tw.object_pose()
    R = T[:3, :3]
    staves = [m.geom(f"part{i}").id for i in range(12)]
    c = R @ (np.mean(m.geom_pos[staves], axis=0) + [0, 0, 0.006 - 0.05]) + T[:3, 3]
    x = np.cross([0, 0, 1.0], R[:, 2])
    z = np.array([0, 0, -1.0])
    return _frame(x / np.linalg.norm(x), z, c - 0.19 * z)


def grasp_t_brick(tw: Twin) -> np.ndarray:
    """Top-down across the stem."""
    m, T = tw.model, tw.object_pose()
    c = T[:3, :3] @ m.geom_pos[m.geom("part1").id] + T[:3, 3]
    c[2] = 0.03
    z = np.array([0, 0, -1.0])
    return _frame(T[:3, 0], z, c - 0.19 * z)


def arm_ik(tw: Twin, arm: str, T_world_grasp: np.ndarray, q0: np.ndarray) -> np.ndarray:
    ix = tw.scene.arms[arm]
    qpos = tw.data.qpos.copy()
    qpos[ix.qpos] = q0
    q, res = solve_site_ik(tw.model, ix.grasp_site, ix.qpos, ix.dof, T_world_grasp, qpos)
    assert res < 1e-6, f"IK residual {res}"
    return q


def cartesian_move(tw: Twin, arm: str, T0: np.ndarray, T1: np.ndarray, duration: float) -> None:
    """Straight-line TCP move (orientation of T0 kept), smoothstep timing, streamed at 500 Hz."""
    n = int(duration / tw.dt)
    q_prev = tw.get_q(arm)
    for k in range(1, n + 1):
        s = k / n
        s = 3 * s * s - 2 * s**3
        T = T0.copy()
        T[:3, 3] = T0[:3, 3] + s * (T1[:3, 3] - T0[:3, 3])
        q = arm_ik(tw, arm, T, q_prev)
        tw.command(arm, q, (q - q_prev) / tw.dt)
        q_prev = q
        tw.step()


def joint_move(tw: Twin, arm: str, q1: np.ndarray, duration: float) -> None:
    q0 = tw.get_q(arm)
    n = int(duration / tw.dt)
    for k in range(1, n + 1):
        s = k / n
        s = 3 * s * s - 2 * s**3
        tw.command(arm, q0 + s * (q1 - q0))
        tw.step()


def pick_and_hold(task: str, grasp_fn, arm: str = "left", hold_s: float = 10.0):
    """Approach, close, lift 0.2 m, turn the wrist 90 deg, hold. Returns (slip [m], slip [deg])."""
    tw = Twin(task)
    tw.step(100)
    G = grasp_fn(tw)
    pre = G.copy()
    pre[2, 3] += 0.1
    tw.set_q(arm, arm_ik(tw, arm, pre, tw.get_q(arm)))
    tw.step(50)
    cartesian_move(tw, arm, pre, G, 1.0)
    tw.step(100)
    tw.gripper(arm, close=True)
    tw.step(300)
    T_go0 = np.linalg.inv(tw.grasp_pose(arm)) @ tw.object_pose()
    up = G.copy()
    up[2, 3] += 0.2
    cartesian_move(tw, arm, G, up, 1.5)
    q1 = tw.get_q(arm)
    q1[5] += np.pi / 2
    joint_move(tw, arm, q1, 1.5)
    tw.step(int(hold_s / tw.dt))
    T_go1 = np.linalg.inv(tw.grasp_pose(arm)) @ tw.object_pose()
    dR = T_go0[:3, :3].T @ T_go1[:3, :3]
    ang = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    return tw, float(np.linalg.norm(T_go1[:3, 3] - T_go0[:3, 3])), float(ang)
