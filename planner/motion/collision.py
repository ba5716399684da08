"""Exact collision checking of cell states on the twin's MuJoCo model.

A state is both arms' joints, both gripper openings, and the object either resting at a
pose or held by one gripper with a fixed T_grasp_object. Counted as collisions (DESIGN 9,
Succ %): robot-robot, robot-scene, held object-scene, and robot-object except the holding
gripper's own contact with the object it holds. Robot links must keep
`robot_clearance` from each other; other contacts count when they penetrate deeper than
their tolerance (resting and held contacts touch at distance ~0).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from twin.cell import ARMS
from twin.scene import Scene
from twin.sim import set_free_pose, site_pose


@dataclass(frozen=True)
class Held:
    arm: str  #: the gripper holding the object
    T_grasp_object: np.ndarray  #: (4, 4) object pose in that gripper's grasp frame


@dataclass(frozen=True)
class Contact:
    kind: str  #: robot-robot | robot-scene | object-scene | robot-object
    geom1: str
    geom2: str
    dist: float  #: [m] negative = penetration


class CellChecker:
    """Owns an MjData of the scene model; not thread-safe (one per thread)."""

    def __init__(
        self,
        scene: Scene,
        tol: float = 5e-4,
        object_tol: float = 2e-3,
        robot_clearance: float = 3e-3,
    ):
        """tol: [m] penetration allowed robot-scene and robot-object; object_tol: [m] for the
        held object against the scene (it touches its support when placed); robot_clearance:
        [m] minimum distance between robot links (of both arms and of one arm with itself),
        so the servo's small tracking error never brings links into contact."""
        self.scene = scene
        self.m = copy.deepcopy(scene.model)  # own copy: margins changed for detection only
        m = self.m
        self.d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, self.d, m.key("home").id)
        self.tol, self.object_tol, self.clearance = tol, object_tol, robot_clearance
        self.owner = np.full(m.nbody, "", dtype=object)  # body -> "left"/"right"/"object"/""
        self.gripper_of = np.full(m.nbody, "", dtype=object)
        for a in ARMS:
            for b in scene.arms[a].body_ids:
                self.owner[b] = a
                if "/gripper/" in m.body(b).name:
                    self.gripper_of[b] = a
        self.owner[scene.object_body] = "object"
        for b in range(m.nbody):
            if self.owner[b] in ARMS:
                m.geom_margin[m.geom_bodyid == b] = robot_clearance
        code = {"": 0, "left": 1, "right": 2, "object": 3}
        self._geom_owner = np.array([code[self.owner[b]] for b in m.geom_bodyid])
        self._geom_gripper = np.array([code[self.gripper_of[b]] for b in m.geom_bodyid])
        self.T_world_object = scene.task.T_world_object_init.copy()
        self.held: Held | None = None

    # --- state ---------------------------------------------------------------------------
    def set_state(
        self,
        q: dict[str, np.ndarray],
        width: dict[str, float] | None = None,
        held: Held | None = None,
        T_world_object: np.ndarray | None = None,
    ) -> None:
        """Arms at q[arm] (6,), grippers at width[arm] [m]; object held or resting."""
        d, sc = self.d, self.scene
        for a, qa in q.items():
            d.qpos[sc.arms[a].qpos] = qa
        for a, w in (width or {}).items():
            d.qpos[sc.arms[a].gripper_qpos] = w / 2
        self.held = held
        if T_world_object is not None:
            self.T_world_object = np.asarray(T_world_object, float)
        if held is not None:
            mujoco.mj_kinematics(self.m, d)
            self.T_world_object = self.grasp_pose(held.arm) @ held.T_grasp_object
        set_free_pose(d, sc.object_qpos, self.T_world_object)
        mujoco.mj_kinematics(self.m, d)

    def grasp_pose(self, arm: str) -> np.ndarray:
        return site_pose(self.d, self.scene.arms[arm].grasp_site)

    # --- queries -------------------------------------------------------------------------
    def _pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(geom pairs (n, 2), distances (n,), kind codes (n,)) of counted contacts."""
        m, d = self.m, self.d
        mujoco.mj_collision(m, d)
        if d.ncon == 0:
            return np.zeros((0, 2), int), np.zeros(0), np.zeros(0, int)
        g = d.contact.geom[: d.ncon]
        dist = d.contact.dist[: d.ncon]
        o = self._geom_owner[g]  # (n, 2): 0 scene, 1 left, 2 right, 3 object
        robot = (o == 1) | (o == 2)
        obj = o == 3
        kind = np.full(len(g), -1)
        kind[robot[:, 0] & robot[:, 1]] = 0  # robot-robot (or self)
        kind[(robot[:, 0] & (o[:, 1] == 0)) | (robot[:, 1] & (o[:, 0] == 0))] = 1  # robot-scene
        ro = (robot[:, 0] & obj[:, 1]) | (robot[:, 1] & obj[:, 0])
        if self.held is not None:
            hg = self._geom_gripper[g] == (1 if self.held.arm == "left" else 2)
            ro &= ~(hg[:, 0] | hg[:, 1])
            kind[(obj[:, 0] & (o[:, 1] == 0)) | (obj[:, 1] & (o[:, 0] == 0))] = 2
        kind[ro] = 3
        limit = np.where(kind >= 2, -self.object_tol, -self.tol)
        limit = np.where(kind == 0, self.clearance, limit)
        sel = (kind >= 0) & (dist < limit)
        return g[sel], dist[sel], kind[sel]

    def contacts(self) -> list[Contact]:
        """Collisions of the current state (see module doc)."""
        g, dist, kind = self._pairs()
        names = ("robot-robot", "robot-scene", "object-scene", "robot-object")
        return [
            Contact(names[k], self.m.geom(a).name, self.m.geom(b).name, float(x))
            for (a, b), x, k in zip(g, dist, kind, strict=True)
        ]

    def collides(self) -> bool:
        """Fast boolean query of the current state."""
        return len(self._pairs()[1]) > 0

    def in_collision(self) -> bool:
        return self.collides()

    def free_branches(
        self, arm: str, q: np.ndarray, ok: np.ndarray, state: dict[str, np.ndarray], **ctx
    ) -> np.ndarray:
        """(K,) mask of the IK branches q (K, 6) of arm that are valid (ok (K,)) and free of
        collision with the other arms at state[other] (ctx: set_state's width, held,
        T_world_object)."""
        free = np.zeros(len(q), bool)
        for j in np.flatnonzero(ok):
            self.set_state({**state, arm: q[j]}, **ctx)
            free[j] = not self.collides()
        return free

    def check(self, q: dict[str, np.ndarray], **kw) -> list[Contact]:
        self.set_state(q, **kw)
        return self.contacts()
