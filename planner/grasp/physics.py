"""Physics re-check of grasps in MuJoCo: close, lift, rotate and shake under gravity.

Scene: grasp.scene (gripper on a mocap body, object free, docs/libraries.md §5 contact
settings, timestep 2 ms, implicitfast, elliptic cone, impratio 100). Sequence per grasp:
fingers at the pre-grasp opening, gravity off, squeeze for `close_s`; gravity on, hold; lift
0.2 m; rotate the hand 90 deg about world x and back, then about world y and back (so gravity
acts along several grasp-frame directions); shake +-2 cm along x, y, z at 3 Hz; hold.
Success: the object's pose in the gripper frame drifts < `max_drift_m` and < `max_drift_deg`
from the pose after closing, and both pads still touch it.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .objects import GraspObject
from .scene import GraspScene, build_scene


@dataclass(frozen=True)
class PhysicsConfig:
    close_s: float = 0.3  #: [s] squeeze with gravity off
    hold_s: float = 0.2  #: [s] hold after gravity on and at the end
    lift_s: float = 0.4  #: [s] lift 0.2 m
    rot_s: float = 0.4  #: [s] each 90 deg rotation (and each return)
    shake_s: float = 0.5  #: [s] shaking
    max_drift_m: float = 0.015  #: [m]
    max_drift_deg: float = 15.0  #: [deg]


@dataclass(frozen=True)
class PhysicsResult:
    ok: bool
    drift_m: float  #: [m] object translation in the gripper frame
    drift_deg: float  #: [deg] object rotation in the gripper frame


def _smooth(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u * u * (3 - 2 * u)


def _rot(axis: np.ndarray, ang: float) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, axis, ang)
    M = np.empty(9)
    mujoco.mju_quat2Mat(M, q)
    return M.reshape(3, 3)


def _hand_path(cfg: PhysicsConfig):
    """Yields (dt_total [s], fn(t) -> (dp (3,), R (3,3), gravity_on)) segments."""
    ex, ey = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    lift = np.array([0, 0, 0.2])
    segs = [(cfg.close_s, lambda u: (np.zeros(3), np.eye(3), False))]
    segs.append((cfg.hold_s, lambda u: (np.zeros(3), np.eye(3), True)))
    segs.append((cfg.lift_s, lambda u: (lift * _smooth(u), np.eye(3), True)))
    for ax in (ex, ey):
        segs.append((cfg.rot_s, lambda u, ax=ax: (lift, _rot(ax, np.pi / 2 * _smooth(u)), True)))
        segs.append(
            (cfg.rot_s, lambda u, ax=ax: (lift, _rot(ax, np.pi / 2 * _smooth(1 - u)), True))
        )

    def shake(u):
        ph = 2 * np.pi * 3.0 * u * cfg.shake_s
        k = min(int(u * 3), 2)
        dp = np.zeros(3)
        dp[k] = 0.02 * np.sin(ph)
        return lift + dp, np.eye(3), True

    segs.append((cfg.shake_s, shake))
    segs.append((cfg.hold_s, lambda u: (lift, np.eye(3), True)))
    return segs


def _rel_pose(sc: GraspScene) -> tuple[np.ndarray, np.ndarray]:
    d = sc.data
    Rh = d.xmat[sc.hand_body].reshape(3, 3)
    Ro = d.xmat[sc.obj_body].reshape(3, 3)
    return Rh.T @ (d.xpos[sc.obj_body] - d.xpos[sc.hand_body]), Rh.T @ Ro


def physics_check(
    sc: GraspScene, T_obj_grasp: np.ndarray, width_pre: float, cfg: PhysicsConfig | None = None
) -> PhysicsResult:
    """Run the close-lift-rotate-shake sequence for one grasp (object starts at the origin)."""
    cfg = cfg or PhysicsConfig()
    m, d = sc.model, sc.data
    mujoco.mj_resetData(m, d)
    sc.set_grasp(T_obj_grasp, width_pre)
    d.ctrl[0] = -0.02
    p0 = T_obj_grasp[:3, 3].copy()
    R0 = T_obj_grasp[:3, :3].copy()
    tcp = p0 + R0[:, 2] * 0.19
    q = np.empty(4)
    dt = m.opt.timestep
    ref = None
    for dur, fn in _hand_path(cfg):
        n = max(1, int(round(dur / dt)))
        for i in range(n):
            dp, R, grav = fn((i + 1) / n)
            m.opt.gravity[2] = -9.81 if grav else 0.0
            if grav and ref is None:
                ref = _rel_pose(sc)
            # rotate about the TCP, then translate
            Rn = R @ R0
            d.mocap_pos[0] = tcp + dp - Rn[:, 2] * 0.19
            mujoco.mju_mat2Quat(q, np.ascontiguousarray(Rn).reshape(-1))
            d.mocap_quat[0] = q
            mujoco.mj_step(m, d)
        if not np.isfinite(d.qpos).all():
            return PhysicsResult(False, np.inf, 180.0)
    p1, R1 = _rel_pose(sc)
    dp = float(np.linalg.norm(p1 - ref[0]))
    cosang = np.clip((np.trace(ref[1].T @ R1) - 1) / 2, -1, 1)
    dang = float(np.degrees(np.arccos(cosang)))
    geoms, _ = sc.contacts()
    touching = all(np.isin(g, geoms) for g in sc.pad_geoms)
    ok = touching and dp < cfg.max_drift_m and dang < cfg.max_drift_deg
    return PhysicsResult(bool(ok), dp, dang)


class PhysicsChecker:
    """Physics checks for one object (compiles its scene once)."""

    def __init__(self, obj: GraspObject, cfg: PhysicsConfig | None = None):
        self.scene = build_scene(obj)
        self.cfg = cfg or PhysicsConfig()

    def check(self, T: np.ndarray, width_pre: np.ndarray) -> list[PhysicsResult]:
        """T (G, 4, 4) object frame, width_pre (G,) [m] -> one result per grasp."""
        T = np.asarray(T, float).reshape(-1, 4, 4)
        w = np.broadcast_to(np.asarray(width_pre, float), (len(T),))
        return [physics_check(self.scene, T[i], float(w[i]), self.cfg) for i in range(len(T))]
