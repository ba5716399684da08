"""Exact signed distance to the scene's static primitive geoms, batched in torch.

The screen's voxel grid (planner.selection.sdf, 2 cm) cannot tell a fingertip 3 mm inside a
12 mm stand plate from one 3 mm above it, and those are the grasps the exact check then
rejects (closed fingers under a plate's edge at the pick, into the target support at the
place). The scene's static collision geoms (table, plates, posts, walls, shelves) are boxes,
cylinders, spheres, capsules or planes in almost every task file; their signed distances
are closed form, so the screen can be exact for them at a few microseconds per thousand
points. Geoms of other types (meshes, ellipsoids) are not covered: `covered` says whether
every static geom was, and the screen keeps the voxel grid for the rest.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
import torch

from twin.scene import geom_label

_G = mujoco.mjtGeom
PRIMITIVES = (_G.mjGEOM_BOX, _G.mjGEOM_CYLINDER, _G.mjGEOM_SPHERE, _G.mjGEOM_CAPSULE,
              _G.mjGEOM_PLANE)  # fmt: skip


@dataclass
class _Group:
    R: torch.Tensor  #: (G, 3, 3) geom-to-world rotations
    p: torch.Tensor  #: (G, 3) geom positions (world)
    size: torch.Tensor  #: (G, 3) MuJoCo sizes
    #: derived: (3, 3 G) the rotations side by side (Rc.T @ x = R_g^T x for all g), and
    #: (G, 3) p_g R_g (row vectors)
    Rc: torch.Tensor = field(init=False, repr=False)
    pR: torch.Tensor = field(init=False, repr=False)

    def __post_init__(self):
        self.Rc = self.R.permute(1, 0, 2).reshape(3, -1).contiguous()
        self.pR = torch.einsum("gi,gij->gj", self.p, self.R)


class PrimitiveSDF:
    """Signed distance [m] from world points to the nearest static primitive geom of a
    scene (negative inside). `PrimitiveSDF(scene)(p)` with p (..., 3) -> (...)."""

    def __init__(self, scene, near: np.ndarray | None = None, radius: float = 0.35):
        """near, radius: only the geoms that come within radius [m] of the point near (3,)
        (all of them when near is None)."""
        m = scene.model
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        ids = np.asarray(scene.scene_geoms, int)
        if near is not None:
            far = np.linalg.norm(d.geom_xpos[ids] - np.asarray(near), axis=1) - m.geom_rbound[ids]
            plane = m.geom_type[ids] == _G.mjGEOM_PLANE
            ids = ids[(far <= radius) | plane]
        self.covered = True
        self.names: list[str] = []
        groups: dict[int, list[int]] = {}
        for g in ids:
            t = int(m.geom_type[g])
            if t not in PRIMITIVES:
                self.covered = False
                continue
            groups.setdefault(t, []).append(int(g))
            self.names.append(geom_label(m, int(g)))
        self.groups: dict[int, _Group] = {}
        for t, gs in groups.items():
            self.groups[t] = _Group(
                R=torch.as_tensor(d.geom_xmat[gs].reshape(-1, 3, 3), dtype=torch.float32),
                p=torch.as_tensor(d.geom_xpos[gs], dtype=torch.float32),
                size=torch.as_tensor(m.geom_size[gs], dtype=torch.float32),
            )

    def __call__(self, p: torch.Tensor) -> torch.Tensor:
        lead = p.shape[:-1]
        return self.planes(p.reshape(-1, 3).to(torch.float32).T).reshape(lead)

    def planes(self, X: torch.Tensor) -> torch.Tensor:
        """Signed distance (P,) at world points given as coordinate rows X (3, P) float32."""
        best = torch.full((X.shape[1],), 1e3)
        for t, g in self.groups.items():
            # the points in each geom's frame, one matrix product for all the group's geoms
            # (x R - p R), laid out (G, 3, P) so that every step below works on contiguous
            # (G, P) planes of one coordinate: ~10x faster than reductions over a last axis
            # of 3 on the screen's 10^5 finger points, the same values to 1e-7 m
            q = (g.Rc.T @ X).view(len(g.p), 3, X.shape[1]).sub_(g.pR[:, :, None])
            s = g.size[:, :, None]
            x, y, z = q[:, 0], q[:, 1], q[:, 2]
            if t == _G.mjGEOM_BOX:
                e = q.abs_().sub_(s)  # x, y, z now hold |q| - size
                inner = torch.maximum(torch.maximum(x, y), z).clamp_max_(0)
                e.clamp_min_(0).square_()
                dist = (x + y).add_(z).sqrt_().add_(inner)
            elif t == _G.mjGEOM_CYLINDER:
                r = (x * x).add_(y * y).sqrt_().sub_(s[:, 0])
                h = z.abs().sub_(s[:, 1])
                inner = torch.maximum(r, h).clamp_max_(0)
                dist = (r.clamp_min(0).square_() + h.clamp_min(0).square_()).sqrt_().add_(inner)
            elif t == _G.mjGEOM_SPHERE:
                dist = (x * x).add_(y * y).add_(z * z).sqrt_().sub_(s[:, 0])
            elif t == _G.mjGEOM_CAPSULE:
                dz = z - torch.minimum(torch.maximum(z, -s[:, 1]), s[:, 1])
                dist = (x * x).add_(y * y).add_(dz * dz).sqrt_().sub_(s[:, 0])
            else:  # plane: the half-space below z = 0 of its frame
                dist = z
            best = torch.minimum(best, dist.amin(0))
        return best


def finger_points(spacing: float = 0.005, palm: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Points (K, 3) on the surfaces of the gripper's finger and pad collision boxes (grasp
    frame, pads touching at x = 0) and their side (K,): -1 left finger, +1 right, 0 the palm
    (palm=True adds its boxes); the fingers at an opening w are the points with
    x += side * w / 2."""
    from twin.gripper import gripper_geometry

    pts, side = [], []
    for _name, c, h, sd in gripper_geometry().boxes:
        if sd == 0 and not palm:
            continue
        c, h = np.asarray(c, float), np.asarray(h, float)
        n = np.maximum(2, np.ceil(2 * h / spacing).astype(int) + 1)
        axes = [np.linspace(-h[i], h[i], n[i]) for i in range(3)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        on_face = (np.abs(np.abs(g) - h) < 1e-9).any(1)
        g = g[on_face] + c
        pts.append(g)
        side.append(np.full(len(g), float(sd)))
    return np.concatenate(pts), np.concatenate(side)


def gripper_boxes(width: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (n, K, 3) and half extents (K, 3) of the gripper's collision boxes in its grasp
    frame (axis-aligned there), the fingers at openings width (n,) [m]."""
    from twin.gripper import gripper_geometry

    boxes = gripper_geometry().boxes
    c = np.array([b[1] for b in boxes], float)
    h = np.array([b[2] for b in boxes], float)
    side = np.array([b[3] for b in boxes], float)
    C = np.repeat(c[None], len(width), 0)
    C[..., 0] += side[None] * np.asarray(width, float)[:, None] / 2
    return C, h


def grippers_overlap(GA, wA, GB, wB, margin: float = 0.0) -> np.ndarray:
    """Whether two grippers, at poses GA and GB (P, 4, 4) in one frame with openings wA, wB
    (P,), intersect (any collision box of one within `margin` [m] of one of the other):
    the separating-axis test of oriented boxes, batched (P,). At a handover both grippers
    hold the object, so this depends on the two grasps alone, not on the arms."""
    GA, GB = np.asarray(GA, float), np.asarray(GB, float)
    CA, h = gripper_boxes(wA)
    CB, _ = gripper_boxes(wB)
    a = h + margin / 2  # (K, 3)
    RA, RB = GA[:, :3, :3], GB[:, :3, :3]
    pa = CA @ RA.transpose(0, 2, 1) + GA[:, None, :3, 3]  # (P, K, 3) centres, common frame
    pb = CB @ RB.transpose(0, 2, 1) + GB[:, None, :3, 3]
    R = RA.transpose(0, 2, 1) @ RB  # (P, 3, 3): B's axes in A's frame
    AR = np.abs(R) + 1e-9
    t = np.einsum("pji,pklj->pkli", RA, pb[:, None, :, :] - pa[:, :, None, :])  # (P,K,K,3)
    A_ = a[None, :, None, :]  # (1, K, 1, 3) A's half extents per box
    B_ = a[None, None, :, :]  # (1, 1, K, 3)
    sep = np.zeros(t.shape[:3], bool)
    for i in range(3):  # A's face axes
        rb = (B_ * AR[:, None, None, i, :]).sum(-1)
        sep |= np.abs(t[..., i]) > A_[..., i] + rb
    for j in range(3):  # B's face axes
        ra = (A_ * AR[:, None, None, :, j]).sum(-1)
        tj = (t * R[:, None, None, :, j]).sum(-1)
        sep |= np.abs(tj) > ra + B_[..., j]
    for i in range(3):  # edge-edge axes
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra = A_[..., i1] * AR[:, None, None, i2, j] + A_[..., i2] * AR[:, None, None, i1, j]
            rb = B_[..., j1] * AR[:, None, None, i, j2] + B_[..., j2] * AR[:, None, None, i, j1]
            v = t[..., i2] * R[:, None, None, i1, j] - t[..., i1] * R[:, None, None, i2, j]
            sep |= np.abs(v) > ra + rb
    return (~sep).any(axis=(1, 2))
