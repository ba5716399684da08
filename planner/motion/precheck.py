"""The batched sphere pre-check in front of the exact collision check (MotionConfig.
sphere_precheck): arm links as spheres inside their collision geoms, forward kinematics
batched over states, conservative rejections only; the exact check stays the final word."""

from __future__ import annotations

import mujoco
import numpy as np

from planner.motion.collision import CellChecker, _quat_mat
from twin.cell import ARMS


def _inner_spheres(gtype: int, size: np.ndarray, step_frac: float = 1.5, r_min: float = 0.02):
    """(centres (k, 3) in the geom frame, radii (k,)) of spheres inside one primitive geom:
    anything they touch the geom touches at least as deeply. Empty for other geom types."""
    G = mujoco.mjtGeom
    gtype = int(gtype)
    if min(size[:3] if gtype == G.mjGEOM_BOX else size[:2]) < r_min:
        return np.zeros((0, 3)), np.zeros(0)  # fingers and pads: left to the exact check
    if gtype == int(G.mjGEOM_SPHERE):
        return np.zeros((1, 3)), np.array([size[0]])
    if gtype in (int(G.mjGEOM_CYLINDER), int(G.mjGEOM_CAPSULE)):
        r, h = float(size[0]), float(size[1])
        reach = h if gtype == int(G.mjGEOM_CAPSULE) else h - r
        if reach <= 0:  # a flat cylinder: spheres of its half-height, centre and ring
            ang = np.linspace(0, 2 * np.pi, 7)[:-1]
            ring = np.c_[(r - h) * np.cos(ang), (r - h) * np.sin(ang), np.zeros(6)]
            return np.vstack([np.zeros((1, 3)), ring]), np.full(7, h)
        n = max(2, int(np.ceil(2 * reach / (step_frac * r))) + 1)
        z = np.linspace(-reach, reach, n)
        return np.c_[np.zeros((n, 2)), z], np.full(n, r)
    if gtype == int(G.mjGEOM_BOX):
        h = np.asarray(size[:3], float)
        r = float(h.min())
        axes = [np.linspace(-(hi - r), hi - r, max(1, int(np.ceil((hi - r) / r)) + 1))
                for hi in h]  # fmt: skip
        c = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        return c, np.full(len(c), r)
    return np.zeros((0, 3)), np.zeros(0)


def _arm_spheres(m, ix) -> dict:
    """One arm's hinge chain (fixed transforms, axis signs) and the spheres inside the
    collision geoms of every body that moves with it."""
    hinge = [b for b in ix.body_ids if m.body_jntnum[b] == 1
             and m.jnt_type[m.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_HINGE]  # fmt: skip
    P = []
    for b in hinge:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = _quat_mat(m.body_quat[b]), m.body_pos[b]
        P.append(T)
    axes = np.array([m.jnt_axis[m.body_jntadr[b]] for b in hinge])
    if not np.allclose(np.abs(axes[:, 2]), 1.0):
        raise ValueError("SpherePrecheck expects hinges about the body z axis")
    # spheres per body, and which hinge body each body rides on
    cent, rad, body, geom = [], [], [], []
    moving = set()  # bodies at or below the first hinge (the base does not move)
    for b in ix.body_ids:
        p = int(b)
        while p and p != hinge[0]:
            p = int(m.body_parentid[p])
        if p == hinge[0]:
            moving.add(int(b))
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        if b not in moving or not (m.geom_contype[g] or m.geom_conaffinity[g]):
            continue
        c, r = _inner_spheres(m.geom_type[g], m.geom_size[g])
        if not len(r):
            continue
        Rg = _quat_mat(m.geom_quat[g])
        cent.append(c @ Rg.T + m.geom_pos[g])
        rad.append(r)
        body.append(np.full(len(r), b))
        geom.append(np.full(len(r), g))
    return dict(
        hinge=np.array(hinge),
        P=np.array(P),
        sign=np.sign(axes[:, 2]),
        base=int(m.body_parentid[hinge[0]]),
        c_body=np.concatenate(cent),
        r=np.concatenate(rad),
        body=np.concatenate(body),
        geom=np.concatenate(geom),
    )


class SpherePrecheck:
    """Batched, vectorised rejection of cell states before the exact check.

    Each arm link carries spheres inside its collision geoms (cylinders, capsules, boxes):
    when such a sphere penetrates a scene box deeper than the exact check's tolerance (plus
    `slack`), or two spheres of different arms come closer than the robot clearance (minus
    `slack`), the state collides as the exact check counts it, so it is rejected without
    MuJoCo. Everything else goes to the exact check, which stays the final word. (einsum, not
    BLAS matmul: on a busy 2-core box OpenBLAS's threads made the same products 8x slower.) Forward
    kinematics of the six hinges is batched over states in numpy; the links behind the last
    hinge (the gripper, its fingers at the context's opening) ride along rigidly.
    """

    def __init__(self, checker: CellChecker, slack: float = 1e-3):
        m, sc = checker.m, checker.scene
        self.ch, self.slack = checker, slack
        self.arms = {a: _arm_spheres(m, sc.arms[a]) for a in ARMS}
        # scene boxes (other scene geoms are left to the exact check)
        boxes = [g for g in sc.scene_geoms if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
        self.box_geom = np.array(boxes, int)
        d0 = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d0, m.key("home").id)
        mujoco.mj_kinematics(m, d0)
        self.box_pos = d0.geom_xpos[self.box_geom].copy()
        self.box_R = d0.geom_xmat[self.box_geom].reshape(-1, 3, 3).copy()
        self.box_half = m.geom_size[self.box_geom].copy()

        def compatible(g1, g2):
            return bool((m.geom_contype[g1] & m.geom_conaffinity[g2])
                        or (m.geom_contype[g2] & m.geom_conaffinity[g1]))  # fmt: skip

        for a in ARMS:
            A = self.arms[a]
            A["box_ok"] = np.array([[compatible(g, b) for b in self.box_geom] for g in A["geom"]],
                                   bool).reshape(len(A["geom"]), len(self.box_geom))  # fmt: skip
        L, R = self.arms["left"], self.arms["right"]
        self.arm_ok = np.array([[compatible(g1, g2) for g2 in R["geom"]] for g1 in L["geom"]])
        # within one arm: sphere pairs on bodies that are neither the same, parent and child,
        # nor excluded in the model (the pairs MuJoCo checks), kept apart by the clearance
        excl = {(int(e >> 16), int(e & 0xFFFF)) for e in m.exclude_signature}
        for a in ARMS:
            A = self.arms[a]
            b, g = A["body"], A["geom"]
            I, J = np.triu_indices(len(b), 1)
            keep = [
                i for i, (x, y) in enumerate(zip(b[I], b[J], strict=True))
                if x != y and m.body_parentid[x] != y and m.body_parentid[y] != x
                and (x, y) not in excl and (y, x) not in excl and compatible(g[I[i]], g[J[i]])
            ]  # fmt: skip
            A["self_i"], A["self_j"] = I[keep], J[keep]
            A["self_d2"] = (A["r"][I[keep]] + A["r"][J[keep]] + checker.clearance - slack) ** 2
        reach = L["r"][:, None] + R["r"][None, :] + checker.clearance - slack
        self._arm_d2 = np.where(self.arm_ok, reach**2, -1.0)  # squared centre distances
        self.stats = {"states": 0, "rejected": 0}

    def _rigid(self, a: str):
        """Each sphere body's pose relative to its hinge body, from the checker's current
        MuJoCo state (fixed while the context holds: the fingers move with the opening only)."""
        A, d = self.arms[a], self.ch.d
        hinge = A["hinge"].tolist()
        out = np.zeros((len(A["r"]), 4, 4))
        for i, b in enumerate(A["body"]):
            h = b
            while h not in hinge:
                h = self.ch.m.body_parentid[h]
            Xh, Xb = np.eye(4), np.eye(4)
            Xh[:3, :3], Xh[:3, 3] = d.xmat[h].reshape(3, 3), d.xpos[h]
            Xb[:3, :3], Xb[:3, 3] = d.xmat[b].reshape(3, 3), d.xpos[b]
            out[i] = np.linalg.inv(Xh) @ Xb
            out[i, 3, 3] = hinge.index(h)  # which hinge (stored in the unused corner)
        return out

    def context(self) -> None:
        """Read the rigid parts (base pose, gripper at its opening) from the checker's state;
        call after CellChecker.set_state whenever the widths change."""
        d = self.ch.d
        self._ctx = {}
        for a in ARMS:
            A = self.arms[a]
            Xb = np.eye(4)
            Xb[:3, :3], Xb[:3, 3] = d.xmat[A["base"]].reshape(3, 3), d.xpos[A["base"]]
            rig = self._rigid(a)
            k = rig[:, 3, 3].astype(int)
            rig[:, 3, 3] = 1.0
            c = np.einsum("sij,sj->si", rig[:, :3, :3], A["c_body"]) + rig[:, :3, 3]
            self._ctx[a] = (Xb, k, c)

    def _centres(self, a: str, Q: np.ndarray) -> np.ndarray:
        """(N, S, 3) world sphere centres of arm a at joint states Q (N, 6)."""
        A = self.arms[a]
        Xb, k, c = self._ctx[a]
        N = len(Q)
        X = np.broadcast_to(Xb, (N, 4, 4))
        frames = []
        ct, st = np.cos(Q * A["sign"]), np.sin(Q * A["sign"])
        for j in range(6):
            Rz = np.zeros((N, 4, 4))
            Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = (
                ct[:, j],
                -st[:, j],
                st[:, j],
                ct[:, j],
            )
            Rz[:, 2, 2] = Rz[:, 3, 3] = 1.0
            X = np.einsum("nij,jk,nkl->nil", X, A["P"][j], Rz, optimize=False)
            frames.append(X)
        out = np.empty((N, len(k), 3))
        for j, X in enumerate(frames):  # the spheres riding on hinge j: one batched matmul
            sel = k == j
            if sel.any():
                out[:, sel] = np.einsum("nij,sj->nsi", X[:, :3, :3], c[sel]) + X[:, None, :3, 3]
        return out

    def rejects(self, q: dict[str, np.ndarray]) -> np.ndarray:
        """(N,) True where the state certainly collides; q[arm]: (N, 6) or (6,) (held fixed)."""
        N = max(np.atleast_2d(v).shape[0] for v in q.values())
        C = {}
        for a in ARMS:
            Q = np.atleast_2d(q[a])
            C[a] = self._centres(a, np.broadcast_to(Q, (N, 6)) if len(Q) == 1 else Q)
        hit = np.zeros(N, bool)
        pen = self.ch.tol + self.slack
        for a in ARMS:
            A = self.arms[a]
            # sphere -> box: the centre in each box frame, distance outside the box
            P = C[a].reshape(-1, 3)
            for b in range(len(self.box_geom)):
                ok = A["box_ok"][:, b]
                out = (
                    np.abs(np.einsum("pj,ji->pi", P - self.box_pos[b], self.box_R[b]))
                    - self.box_half[b]
                )
                outside = np.sqrt((np.maximum(out, 0) ** 2).sum(-1))
                sd = (outside + np.minimum(out.max(-1), 0)).reshape(N, -1)  # signed distance
                hit |= ((sd - A["r"] < -pen) & ok).any(1)
        for a in ARMS:  # self-collision
            A = self.arms[a]
            if len(A["self_i"]):
                dd = C[a][:, A["self_i"]] - C[a][:, A["self_j"]]
                hit |= ((dd**2).sum(-1) < A["self_d2"]).any(1)
        # between the arms: only states whose arms' sphere boxes overlap (most do not)
        lo = [np.min(C[a] - self.arms[a]["r"][:, None], axis=1) for a in ("left", "right")]
        hi = [np.max(C[a] + self.arms[a]["r"][:, None], axis=1) for a in ("left", "right")]
        near = np.all((lo[0] < hi[1] + self.ch.clearance) & (lo[1] < hi[0] + self.ch.clearance), 1)
        near &= ~hit
        if near.any():
            CL, CR = C["left"][near], C["right"][near]
            d2 = (CL**2).sum(-1)[:, :, None] + (CR**2).sum(-1)[:, None, :]
            d2 -= 2 * np.einsum("nsk,ntk->nst", CL, CR)
            hit[near] = (d2 < self._arm_d2).any((1, 2))
        self.stats["states"] += N
        self.stats["rejected"] += int(hit.sum())
        return hit
