"""Exact collision checking of cell states on the twin's MuJoCo model.

A state is both arms' joints, both gripper openings, and the object either resting at a
pose or held by one gripper with a fixed T_grasp_object. Counted as collisions (Succ %,
docs/metrics.md section 1): robot-robot, robot-scene, held object-scene, and robot-object
except the holding gripper's own contact with the object it holds. Robot links must keep
`robot_clearance` from each other; other contacts count when they penetrate deeper than
their tolerance (resting and held contacts touch at distance ~0).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from twin.cell import ARMS
from twin.scene import Scene, geom_label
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
        self._resting = None  #: the resting T_world_object last written to qpos
        self._obj_geoms = np.flatnonzero(m.geom_bodyid == scene.object_body)
        self._obj_pos = m.geom_pos[self._obj_geoms].copy()  # in the object body's frame
        self._obj_R = np.array([_quat_mat(q) for q in m.geom_quat[self._obj_geoms]])
        self._obj_iR = _quat_mat(m.body_iquat[scene.object_body])
        # counted-contact thresholds per geom pair (the rules of _pairs as lookup tables, one
        # per holder: none, left, right), so the boolean query is one gather and a compare
        o, gr = self._geom_owner, self._geom_gripper
        robot = (o == 1) | (o == 2)
        rr = robot[:, None] & robot[None, :]
        rs = (robot[:, None] & (o == 0)[None, :]) | ((o == 0)[:, None] & robot[None, :])
        ro = (robot[:, None] & (o == 3)[None, :]) | ((o == 3)[:, None] & robot[None, :])
        os_ = ((o == 3)[:, None] & (o == 0)[None, :]) | ((o == 0)[:, None] & (o == 3)[None, :])
        self._limit = []
        for holder in (0, 1, 2):
            lim = np.full((m.ngeom, m.ngeom), -np.inf)
            lim[rs] = -tol
            r_o = ro.copy()
            if holder:
                hg = gr == holder
                r_o &= ~(hg[:, None] | hg[None, :])
                lim[os_] = -object_tol
            lim[r_o] = -object_tol
            lim[rr] = robot_clearance
            self._limit.append(lim)
        self.stats = {"exact": 0}
        self._ctx_token = None
        self._init_table_rule(tol)
        # the holding gripper's contacts with the object it holds are never counted: filter
        # them out before the narrowphase with contype/conaffinity bits (bit 0 as the model
        # has it; bit 1 on every colliding geom but the left gripper's, bit 2 but the
        # right's; the object carries bit 0, 1 or 2 by holder), so MuJoCo does not compute
        # them (the pads touch the held object in every held state); no other pair changes
        bits = set(np.unique(m.geom_contype)) | set(np.unique(m.geom_conaffinity))
        if m.npair == 0 and bits <= {0, 1}:
            extra = 2 * (self._geom_gripper != 1) + 4 * (self._geom_gripper != 2)
            og_ = self._geom_owner == 3
            m.geom_contype[~og_] *= 1 + extra[~og_]
            m.geom_conaffinity[~og_] *= 1 + extra[~og_]
            self._obj_bits = (m.geom_contype[og_].copy(), m.geom_conaffinity[og_].copy())
            self._obj_mask = og_
        else:
            self._obj_bits = None
        self._holder_bits = 0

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
        self._ctx_token = None  # an arm_free_fn context is overwritten
        for a, qa in q.items():
            d.qpos[sc.arms[a].qpos] = qa
        for a, w in (width or {}).items():
            d.qpos[sc.arms[a].gripper_qpos] = w / 2
        self.held = held
        self._set_holder_bits(0 if held is None else (1 if held.arm == "left" else 2))
        same = (
            held is None
            and T_world_object is not None
            and self._resting is not None
            and np.array_equal(T_world_object, self._resting)
        )
        if T_world_object is not None and not same:
            self.T_world_object = np.asarray(T_world_object, float)
            self._resting = None
        if held is not None:
            # one kinematics pass for the arms, then the held object's geoms placed directly
            # (what a second pass would compute for them)
            mujoco.mj_kinematics(self.m, d)
            self.T_world_object = self.grasp_pose(held.arm) @ held.T_grasp_object
            self._resting = None
            set_free_pose(d, sc.object_qpos, self.T_world_object)
            R, t = self.T_world_object[:3, :3], self.T_world_object[:3, 3]
            d.geom_xpos[self._obj_geoms] = self._obj_pos @ R.T + t
            d.geom_xmat[self._obj_geoms] = (R @ self._obj_R).reshape(-1, 9)
            b = sc.object_body
            d.xpos[b], d.xmat[b] = t, R.ravel()
            mujoco.mju_mat2Quat(d.xquat[b], R.ravel())
            d.xipos[b] = R @ self.m.body_ipos[b] + t  # the broadphase bounds the body here
            d.ximat[b] = (R @ self._obj_iR).ravel()
            return
        if not same:  # else the same resting pose as the last call: already in qpos
            set_free_pose(d, sc.object_qpos, self.T_world_object)
            if T_world_object is not None:
                self._resting = self.T_world_object.copy()
        mujoco.mj_kinematics(self.m, d)

    def _init_table_rule(self, tol: float) -> None:
        """The arm links' capsules and cylinders against the table slab, besides MuJoCo: its
        capsule-box test misses a capsule that runs through the 5 cm slab with both ends
        outside it (+29 mm reported for a forearm through the table), and such states
        ("free", with an elbow under the table) cannot be reached without passing through
        it. A link end (its lowest point) inside the table's footprint and below its top by
        more than `tol` counts as a robot-scene contact with the table."""
        m, G = self.m, mujoco.mjtGeom
        self._table = None
        ids = [g for g in range(m.ngeom) if m.geom(g).name == "table"]
        if not ids or int(m.geom_type[ids[0]]) != int(G.mjGEOM_BOX):
            return
        link = [
            g for g in range(m.ngeom)
            if self._geom_owner[g] in (1, 2) and self._geom_gripper[g] == 0
            and (m.geom_contype[g] or m.geom_conaffinity[g])
            and int(m.geom_type[g]) in (int(G.mjGEOM_CAPSULE), int(G.mjGEOM_CYLINDER))
            and m.body_jntnum[m.geom_bodyid[g]] + m.body_jntnum[m.body_parentid[m.geom_bodyid[g]]]
        ]  # fmt: skip
        t = ids[0]
        d0 = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d0)
        link = np.array(link, int)
        r, h = m.geom_size[link, 0].copy(), m.geom_size[link, 1].copy()
        capsule = m.geom_type[link] == int(G.mjGEOM_CAPSULE)
        self._table = dict(
            geom=t,
            ids=link,
            r=r,
            h=h,
            capsule=capsule,
            reach=h + r,
            c=d0.geom_xpos[t].copy(),
            R=d0.geom_xmat[t].reshape(3, 3).copy(),
            half=m.geom_size[t].copy(),
            tol=tol,
        )
        top = self._table["c"][2] + self._table["half"][2]
        self._table["thresh"] = top - tol + h + r  # a centre above this: no end below the top
        owner = self._geom_owner[link]
        self._table["sel"] = {
            arms: np.isin(owner, [1 if a == "left" else 2 for a in arms])
            for arms in (("left",), ("right",), ("left", "right"), ("right", "left"))
        }

    def _through_table(self, arms: tuple[str, ...] | None = None) -> tuple[int, float] | None:
        """(robot geom, depth below the table top [m], negative) of the first link end in
        the table's footprint below its top, else None (see _init_table_rule); arms: only
        these arms' links (default: both)."""
        T = self._table
        if T is None:
            return None
        d = self.d
        sel = T["sel"][arms] if arms is not None else slice(None)
        z = d.geom_xpos[T["ids"][sel], 2]
        near = z < T["thresh"][sel]
        if not near.any():
            return None
        sub = np.flatnonzero(near) if arms is None else np.flatnonzero(sel)[near]
        return self._table_ends(sub)

    def _table_ends(self, sub: np.ndarray) -> tuple[int, float] | None:
        T, d = self._table, self.d
        top = T["c"][2] + T["half"][2]
        ids = T["ids"][sub]
        pos, ax = d.geom_xpos[ids], d.geom_xmat[ids][:, [2, 5, 8]]
        r, h, cap = T["r"][sub], T["h"][sub], T["capsule"][sub]
        # lowest point of each end disc (cylinder) or end sphere (capsule)
        drop = np.where(cap, r, r * np.sqrt(np.maximum(0.0, 1.0 - ax[:, 2] ** 2)))
        for sgn in (1.0, -1.0):
            end = pos + sgn * h[:, None] * ax
            low = end[:, 2] - drop
            loc = (end - T["c"]) @ T["R"]
            inside = (np.abs(loc[:, 0]) <= T["half"][0]) & (np.abs(loc[:, 1]) <= T["half"][1])
            hit = inside & (low < top - T["tol"])
            if hit.any():
                k = int(np.flatnonzero(hit)[0])
                return int(ids[k]), float(low[k] - top)
        return None

    def _set_holder_bits(self, holder: int) -> None:
        if self._obj_bits is None or holder == self._holder_bits:
            return
        bit = (1, 2, 4)[holder]
        self.m.geom_contype[self._obj_mask] = self._obj_bits[0] * bit
        self.m.geom_conaffinity[self._obj_mask] = self._obj_bits[1] * bit
        self._holder_bits = holder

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
        through = self._through_table()
        if through is not None:
            g = np.vstack([[[self._table["geom"], through[0]]], g]).astype(int)
            dist, kind = np.r_[through[1], dist], np.r_[1, kind].astype(int)
        return [
            Contact(names[k], geom_label(self.m, a), geom_label(self.m, b), float(x))
            for (a, b), x, k in zip(g, dist, kind, strict=True)
        ]

    def collides(self) -> bool:
        """Fast boolean query of the current state (the same rules as contacts())."""
        m, d = self.m, self.d
        self.stats["exact"] += 1
        if self._table is not None and self._through_table() is not None:
            return True
        mujoco.mj_collision(m, d)
        n = d.ncon
        if n == 0:
            return False
        c = d.contact
        g = c.geom[:n]
        holder = 0 if self.held is None else (1 if self.held.arm == "left" else 2)
        return bool((c.dist[:n] < self._limit[holder][g[:, 0], g[:, 1]]).any())

    def in_collision(self) -> bool:
        return self.collides()

    def arm_free_fn(
        self,
        arm: str | tuple[str, ...],
        q: dict[str, np.ndarray],
        width: dict[str, float] | None = None,
        held: Held | None = None,
        T_world_object: np.ndarray | None = None,
    ):
        """free(q6) -> bool for `arm` moving in a fixed context (arm a tuple of arms:
        free(q6_a, q6_b, ...), one configuration each) (the other arms at q, the
        openings, the object held or resting): the same verdict as set_state + collides(),
        with only this arm's joints written per call (and the held object moved with its
        gripper when this arm holds it). The context is written once here; any set_state
        call in between is noticed and the context written again (`_ctx_token`)."""
        m, d, sc = self.m, self.d, self.scene
        self.set_state(q, width=width, held=held, T_world_object=T_world_object)
        token = object()
        self._ctx_token = token
        arms = (arm,) if isinstance(arm, str) else tuple(arm)
        adrs = [_as_slice(sc.arms[a].qpos) for a in arms]
        adr = adrs[0]
        holder = 0 if held is None else (1 if held.arm == "left" else 2)
        lim = self._limit[holder]
        moves_object = held is not None and held.arm in arms
        if moves_object:
            # the object's free joint set from the grasp site's pose and a second
            # kinematics pass (three MuJoCo calls: cheaper than placing its geoms in numpy)
            site = sc.arms[held.arm].grasp_site
            t_go = np.ascontiguousarray(held.T_grasp_object[:3, 3], dtype=float)
            q_go = np.zeros(4)
            mujoco.mju_mat2Quat(q_go, np.ascontiguousarray(held.T_grasp_object[:3, :3]).ravel())
            q_site = np.zeros(4)
            o = sc.object_qpos
            obj_pos, obj_quat = d.qpos[o : o + 3], d.qpos[o + 3 : o + 7]
            mat2quat, mulpose = mujoco.mju_mat2Quat, mujoco.mju_mulPose
        stats = self.stats
        kin, col = mujoco.mj_kinematics, mujoco.mj_collision
        # the table rule: the static arms' links once (a state with them through the table
        # always collides), the moving arms' per check
        static = tuple(a for a in ARMS if a not in arms)
        stuck = bool(static) and self._through_table(static) is not None
        table = self._table is not None
        if table:
            T = self._table
            sel = T["sel"][arms if len(arms) == 1 or arms in T["sel"] else tuple(ARMS)]
            t_ids, t_thr, t_sub = T["ids"][sel], T["thresh"][sel], np.flatnonzero(sel)
            ends = self._table_ends
        qpos, site_xmat, site_xpos = d.qpos, d.site_xmat, d.site_xpos
        geom_xpos = d.geom_xpos

        def free(q6, *more) -> bool:
            if self._ctx_token is not token:  # the checker was used otherwise: re-apply
                self.set_state(q, width=width, held=held, T_world_object=T_world_object)
                self._ctx_token = token
            qpos[adr] = q6
            for a_, q_ in zip(adrs[1:], more, strict=True):
                qpos[a_] = q_
            kin(m, d)
            if table:
                if stuck:
                    stats["exact"] += 1
                    return False
                near = geom_xpos[t_ids, 2] < t_thr
                if near.any() and ends(t_sub[near]) is not None:
                    stats["exact"] += 1
                    return False
            if moves_object:
                mat2quat(q_site, site_xmat[site])
                mulpose(obj_pos, obj_quat, site_xpos[site], q_site, t_go, q_go)
                kin(m, d)
            col(m, d)
            stats["exact"] += 1
            n = d.ncon
            if n == 0:
                return True
            c = d.contact
            g = c.geom
            return not (c.dist < lim[g[:, 0], g[:, 1]]).any()

        return free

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


# --- batched sphere pre-check (VAMP's idea: spheres inside the robot's collision geoms) ------


def _as_slice(idx):
    """A contiguous index array as a slice (faster to assign through), else as it is."""
    idx = np.asarray(idx)
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


def _quat_mat(q) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, float))
    return m.reshape(3, 3)
