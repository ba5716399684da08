"""Key configurations: analytic IK seeds (8 branches) refined with mink on the twin's model.

The analytic IK is exact for the nominal DH arm; once calibration makes the MJCF deviate
from it, mink (FrameTask on the grasp site, ConfigurationLimit, CollisionAvoidanceLimit)
closes the remaining error to <= 0.5 mm and 0.2 deg on the model the robot really is.
Among collision-free branches the one nearest (wrapped L1) to a reference configuration
is kept, with clearance from the scene as the tie-breaker.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from planner.kinematics import AnalyticIK
from planner.kinematics.limits import wrap_np
from twin.scene import Scene
from twin.sim import site_pose

POS_TOL = 5e-4  #: [m]
ROT_TOL = np.radians(0.2)  #: [rad]


class KeyConfigError(RuntimeError):
    """No collision-free IK solution for a key pose."""


@dataclass(frozen=True)
class KeyConfig:
    q: np.ndarray  #: (6,) [rad]
    branch: int  #: analytic IK branch code
    pos_err: float  #: [m] on the model after refinement
    rot_err: float  #: [rad]
    mink_iters: int


class IKRefiner:
    """mink differential IK on the scene model for one arm's grasp site."""

    def __init__(self, scene: Scene, arm: str, collision_margin: float = 0.005):
        self.scene, self.arm = scene, arm
        m = scene.model
        self.cfg = mink.Configuration(m)
        ix = scene.arms[arm]
        self.site = m.site(ix.grasp_site).name
        self.task = mink.FrameTask(
            self.site, "site", position_cost=1.0, orientation_cost=1.0, lm_damping=1e-6
        )
        arm_geoms = [
            g for g in range(m.ngeom)
            if m.geom_bodyid[g] in set(ix.body_ids.tolist()) and m.geom_contype[g]
            and "pad" not in m.geom(g).name and "finger" not in m.geom(g).name
        ]  # fmt: skip
        self.limits = [mink.ConfigurationLimit(m)]
        if len(scene.scene_geoms):
            self.limits.append(
                mink.CollisionAvoidanceLimit(
                    m,
                    geom_pairs=[(arm_geoms, scene.scene_geoms.tolist())],
                    minimum_distance_from_collisions=collision_margin,
                    collision_detection_distance=0.05,
                )
            )
        self.ix = ix

    def refine(self, qpos: np.ndarray, T_world_grasp: np.ndarray, iters: int = 50):
        """Refine qpos (nq,) so the grasp site reaches T_world_grasp.

        Returns (q (6,), position error [m], rotation error [rad], iterations). When the
        collision-avoidance limit keeps the site from its target (an arm link within 5 mm of
        a fixture at a pose the exact check finds free), again without it: the caller
        checks collisions exactly anyway.
        """
        out = self._refine(qpos, T_world_grasp, iters, self.limits)
        if (out[1] > POS_TOL or out[2] > ROT_TOL) and len(self.limits) > 1:
            out2 = self._refine(qpos, T_world_grasp, iters, self.limits[:1])
            if out2[1] + 0.1 * out2[2] < out[1] + 0.1 * out[2]:
                return out2
        return out

    def _refine(self, qpos, T_world_grasp, iters, limits):
        self.cfg.update(qpos.copy())
        target = mink.SE3.from_rotation_and_translation(
            mink.SO3.from_matrix(T_world_grasp[:3, :3]), T_world_grasp[:3, 3]
        )
        self.task.set_target(target)
        n = 0
        for _ in range(iters + 1):
            err = self.task.compute_error(self.cfg)
            perr, rerr = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
            if perr <= POS_TOL * 0.2 and rerr <= ROT_TOL * 0.2:
                break
            v = mink.solve_ik(self.cfg, [self.task], 0.1, "daqp", damping=1e-6, limits=limits)
            mask = np.zeros(self.cfg.model.nv, bool)
            mask[self.ix.dof] = True
            v[~mask] = 0.0  # only this arm moves
            self.cfg.integrate_inplace(v, 0.1)
            n += 1
        return self.cfg.q[self.ix.qpos].copy(), perr, rerr, n


def nearest_turn(q: np.ndarray, q_near: np.ndarray, margin: float = 0.5) -> np.ndarray:
    """q with each joint moved by whole turns (2 pi) to the value nearest q_near, within the
    UR12e's joint range (the same pose and collision state: one more or one less turn of a
    joint), keeping `margin` [rad] from the range's ends where a turn can. The elbow (range
    +-pi) never changes."""
    from twin.cell import UR12E_Q_MAX, UR12E_Q_MIN

    q, q_near = np.asarray(q, float), np.asarray(q_near, float)
    cand = q[None] + 2 * np.pi * np.arange(-2, 3)[:, None]  # (5, 6): q itself in the middle
    ok = (cand >= UR12E_Q_MIN - 1e-9) & (cand <= UR12E_Q_MAX + 1e-9)
    ok[2] = True  # q itself, even if the caller's value is outside the range
    # a turn within `margin` of the range's end is taken only when it is the only one: the
    # short moves that follow a key pose (approach, lift) must not run into the limit
    room = np.minimum(cand - UR12E_Q_MIN, UR12E_Q_MAX - cand) >= margin
    cost = np.where(ok, np.abs(cand - q_near[None]) + np.where(room, 0.0, 4 * np.pi), np.inf)
    return cand[np.argmin(cost, axis=0), np.arange(len(q))]


def wrapped_l1(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sum over joints of |wrap(a - b)| [rad] (broadcasting, last axis = joints)."""
    return np.abs(wrap_np(np.asarray(a) - np.asarray(b))).sum(axis=-1)


def solve_key_config(
    scene: Scene,
    arm: str,
    T_world_grasp: np.ndarray,
    q_ref: np.ndarray,
    is_free,
    refiner: IKRefiner | None = None,
    qpos_context: np.ndarray | None = None,
    q_given: np.ndarray | None = None,
    exclude: list | tuple = (),
) -> KeyConfig:
    """The best collision-free configuration of `arm` reaching T_world_grasp.

    is_free(q6) -> bool checks the cell with this arm at q6 (the caller sets the context:
    other arm, gripper widths, held object). q_ref (6,): the configuration to stay near.
    q_given (6,): a configuration already chosen (by the selection filter): only its branch
    is refined and checked, no other branch is tried (branch code -1 in the result).
    exclude: configurations (6,) whose branch is not wanted (a result within 0.3 rad of one
    of them, every joint, is skipped): the next branch after a failed one.
    """
    if q_given is not None:
        cands = [(-1, np.asarray(q_given, float))]
    else:
        T_wb = scene.cell.T_world_base(arm)
        ik = AnalyticIK(scene.cell.T_flange_grasp)
        res = ik.solve((np.linalg.inv(T_wb) @ T_world_grasp)[None], q_ref[None])
        cands = [(j, res.q[0, j]) for j in range(8) if res.ok[0, j]]
        if not cands:
            raise KeyConfigError(f"{arm}: pose out of reach (no analytic IK solution)")
        cands.sort(key=lambda c: wrapped_l1(c[1], q_ref))
    refiner = refiner or IKRefiner(scene, arm)
    qpos = scene.model.key("home").qpos.copy() if qpos_context is None else qpos_context.copy()
    for j, q in cands:
        qpos[scene.arms[arm].qpos] = q
        q_ref_ = q
        q, perr, rerr, n = refiner.refine(qpos, T_world_grasp)
        if perr > POS_TOL or rerr > ROT_TOL:
            continue
        if np.abs(q - q_ref_).max() > 0.2:  # refinement jumped to another branch
            continue
        if any(np.abs(q - np.asarray(x)).max() < 0.3 for x in exclude):
            continue
        if is_free(q):
            return KeyConfig(q=q, branch=j, pos_err=perr, rot_err=rerr, mink_iters=n)
    if q_given is not None:
        raise KeyConfigError(
            f"{arm}: the configuration chosen by the selection filter is in collision here "
            "or does not converge on the model"
        )
    raise KeyConfigError(f"{arm}: all {len(cands)} IK branches are in collision or do not converge")


def model_grasp_pose(scene: Scene, arm: str, q: np.ndarray) -> np.ndarray:
    """T_world_grasp (4, 4) of `arm` at q on the scene model (what the robot really reaches)."""
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = m.key("home").qpos
    d.qpos[scene.arms[arm].qpos] = q
    mujoco.mj_kinematics(m, d)
    return site_pose(d, scene.arms[arm].grasp_site)
