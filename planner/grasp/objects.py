"""Procedural training objects: unions of convex parts in the object (body) frame.

Every object is a list of convex parts (vertex sets), so collisions are exact in MuJoCo and
ray/line queries are exact half-space tests. The object frame has its origin at the centre of
mass (volume-weighted over parts, density uniform) and z up for the upright families.
All sizes in metres; every instance has at least one extent that fits the 140 mm stroke.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

FAMILIES = (
    "cup",
    "mug",
    "bowl",
    "box",
    "cylinder",
    "bottle",
    "t_brick",
    "l_brick",
    "bridge",
    "box_union",
)


@dataclass(frozen=True)
class ConvexPart:
    """One convex part: vertices (V, 3) and half-spaces A x <= b (F, 3), (F,), object frame."""

    vertices: np.ndarray
    A: np.ndarray
    b: np.ndarray

    @staticmethod
    def from_vertices(v: np.ndarray) -> ConvexPart:
        v = np.asarray(v, dtype=float)
        hull = ConvexHull(v)
        eq = _unique_planes(hull.equations)
        return ConvexPart(vertices=v[hull.vertices], A=eq[:, :3], b=-eq[:, 3])

    def translated(self, dp: np.ndarray) -> ConvexPart:
        return ConvexPart(self.vertices + dp, self.A, self.b + self.A @ dp)

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.convex.convex_hull(self.vertices)


def _unique_planes(eq: np.ndarray) -> np.ndarray:
    """Merge coplanar hull facets (ConvexHull returns one equation per triangle)."""
    key = np.round(eq, 6)
    _, idx = np.unique(key, axis=0, return_index=True)
    return eq[np.sort(idx)]


@dataclass(frozen=True)
class GraspObject:
    """A training object: convex parts in the object frame (origin at the centre of mass)."""

    name: str
    family: str
    parts: tuple[ConvexPart, ...]
    mass: float  #: [kg]
    extents: np.ndarray = field(default_factory=lambda: np.zeros(3))  #: (3,) [m] AABB size

    def mesh(self) -> trimesh.Trimesh:
        """All parts concatenated (overlapping, not a boolean union)."""
        return trimesh.util.concatenate([p.mesh() for p in self.parts])

    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """Padded half-spaces A (K, F, 3), b (K, F); padding rows are 0 x <= 1."""
        fmax = max(len(p.b) for p in self.parts)
        A = np.zeros((len(self.parts), fmax, 3))
        b = np.ones((len(self.parts), fmax))
        for k, p in enumerate(self.parts):
            A[k, : len(p.b)] = p.A
            b[k, : len(p.b)] = p.b
        return A, b

    def inside(self, x: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(M,) bool: points x (M, 3) deeper than `margin` inside any part."""
        A, b = self.halfspaces()
        s = np.einsum("kfc,mc->mkf", A, x) - b[None]  # <= 0 inside each face
        return (s.max(axis=2) < -margin).any(axis=1)

    def sample_surface(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Points (n, 3) and outward normals (n, 3) on the surface of the union of parts."""
        meshes = [p.mesh() for p in self.parts]
        areas = np.array([m.area for m in meshes])
        pts, nrm = [], []
        got = 0
        while got < n:
            m_draw = rng.multinomial(int(2 * n + 64), areas / areas.sum())
            for mesh, k in zip(meshes, m_draw):
                if k == 0:
                    continue
                p, fi = trimesh.sample.sample_surface(mesh, k, seed=int(rng.integers(2**31)))
                keep = ~self.inside(p, margin=1e-4)
                pts.append(p[keep])
                nrm.append(mesh.face_normals[fi][keep])
                got += int(keep.sum())
        pts, nrm = np.concatenate(pts), np.concatenate(nrm)
        sel = rng.permutation(len(pts))[:n]
        return pts[sel], nrm[sel]


# ----------------------------------------------------------------------------- primitives


def _box(center, half, R=None) -> np.ndarray:
    c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    v = c * np.asarray(half, float)
    if R is not None:
        v = v @ np.asarray(R).T
    return v + np.asarray(center, float)


def _cyl(center, r, half_h, n=20, r_top=None) -> np.ndarray:
    """Prism (frustum if r_top) along z with n sides."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rt = r if r_top is None else r_top
    bot = np.stack([r * np.cos(a), r * np.sin(a), np.full(n, -half_h)], 1)
    top = np.stack([rt * np.cos(a), rt * np.sin(a), np.full(n, half_h)], 1)
    return np.concatenate([bot, top]) + np.asarray(center, float)


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _ring(r_out_bot, r_out_top, h, t, n, z0=0.0) -> list[np.ndarray]:
    """Staves of a (possibly flared) hollow wall from z0 to z0 + h, wall thickness t."""
    out = []
    da = 2 * np.pi / n
    for i in range(n):
        a0, a1 = i * da - 0.55 * da, i * da + 0.55 * da
        pts = []
        for z, ro in ((z0, r_out_bot), (z0 + h, r_out_top)):
            for a in (a0, a1):
                for r in (ro, ro - t):
                    pts.append([r * np.cos(a), r * np.sin(a), z])
        out.append(np.array(pts))
    return out


# ----------------------------------------------------------------------------- families


def _cup(rng, handle: bool) -> list[np.ndarray]:
    r = rng.uniform(0.03, 0.05)
    h = rng.uniform(0.07, 0.12)
    t = rng.uniform(0.004, 0.007)
    tb = rng.uniform(0.005, 0.01)
    parts = _ring(r, r * rng.uniform(1.0, 1.12), h, t, n=14)
    parts.append(_cyl([0, 0, tb / 2], r - 0.5 * t, tb / 2))
    if handle:
        hw = rng.uniform(0.006, 0.01)  # half width (y)
        ht = rng.uniform(0.004, 0.006)  # half thickness
        reach = rng.uniform(0.025, 0.04)
        zb, zt = h * rng.uniform(0.15, 0.3), h * rng.uniform(0.7, 0.85)
        x0 = r - t / 2
        parts.append(_box([x0 + reach / 2, 0, zt], [reach / 2 + ht, hw, ht]))
        parts.append(_box([x0 + reach / 2, 0, zb], [reach / 2 + ht, hw, ht]))
        parts.append(_box([x0 + reach, 0, (zb + zt) / 2], [ht, hw, (zt - zb) / 2 + ht]))
    return parts


def _bowl(rng) -> list[np.ndarray]:
    rt = rng.uniform(0.045, 0.065)
    rb = rt * rng.uniform(0.5, 0.75)
    h = rng.uniform(0.035, 0.06)
    t = rng.uniform(0.004, 0.007)
    tb = rng.uniform(0.005, 0.008)
    parts = _ring(rb, rt, h, t, n=16)
    parts.append(_cyl([0, 0, tb / 2], rb - 0.5 * t, tb / 2))
    return parts


def _boxobj(rng) -> list[np.ndarray]:
    half = rng.uniform(0.015, 0.06, size=3)
    half[rng.integers(3)] = rng.uniform(0.012, 0.045)  # one side clearly graspable
    return [_box([0, 0, 0], half)]


def _cylinder(rng) -> list[np.ndarray]:
    return [_cyl([0, 0, 0], rng.uniform(0.015, 0.05), rng.uniform(0.02, 0.1))]


def _bottle(rng) -> list[np.ndarray]:
    r = rng.uniform(0.025, 0.045)
    hb = rng.uniform(0.08, 0.15)
    rn = rng.uniform(0.01, 0.017)
    hs = rng.uniform(0.015, 0.035)
    hn = rng.uniform(0.02, 0.05)
    return [
        _cyl([0, 0, hb / 2], r, hb / 2),
        _cyl([0, 0, hb + hs / 2], r, hs / 2, r_top=rn),
        _cyl([0, 0, hb + hs + hn / 2], rn, hn / 2),
    ]


def _t_brick(rng) -> list[np.ndarray]:
    L, w, t = rng.uniform(0.08, 0.16), rng.uniform(0.02, 0.05), rng.uniform(0.015, 0.045)
    sl, sw = rng.uniform(0.05, 0.12), rng.uniform(0.015, 0.045)
    return [
        _box([0, 0, 0], [L / 2, w / 2, t / 2]),
        _box([0, -w / 2 - sl / 2 + 0.002, 0], [sw / 2, sl / 2, t / 2]),
    ]


def _l_brick(rng) -> list[np.ndarray]:
    L1, L2 = rng.uniform(0.06, 0.15), rng.uniform(0.05, 0.12)
    w, t = rng.uniform(0.02, 0.045), rng.uniform(0.015, 0.045)
    return [
        _box([L1 / 2, 0, 0], [L1 / 2, w / 2, t / 2]),
        _box([w / 2, w / 2 + L2 / 2 - 0.002, 0], [w / 2, L2 / 2, t / 2]),
    ]


def _bridge(rng) -> list[np.ndarray]:
    L, w, t = rng.uniform(0.1, 0.18), rng.uniform(0.025, 0.055), rng.uniform(0.015, 0.035)
    lh, lw = rng.uniform(0.03, 0.07), rng.uniform(0.015, 0.045)
    parts = [_box([0, 0, lh + t / 2], [L / 2, w / 2, t / 2])]
    for s in (-1, 1):
        parts.append(_box([s * (L / 2 - lw / 2), 0, lh / 2 + 0.001], [lw / 2, w / 2, lh / 2]))
    return parts


def _box_union(rng) -> list[np.ndarray]:
    parts = [_box([0, 0, 0], rng.uniform(0.012, 0.04, size=3))]
    for _ in range(int(rng.integers(1, 4))):
        half = rng.uniform(0.01, 0.035, size=3)
        anchor = parts[int(rng.integers(len(parts)))].mean(axis=0)
        off = rng.uniform(-0.04, 0.04, size=3)
        R = _rz(rng.choice([0.0, np.pi / 4, rng.uniform(0, np.pi)]))
        parts.append(_box(anchor + off, half, R))
    return parts


_BUILDERS = {
    "cup": lambda rng: _cup(rng, handle=False),
    "mug": lambda rng: _cup(rng, handle=True),
    "bowl": _bowl,
    "box": _boxobj,
    "cylinder": _cylinder,
    "bottle": _bottle,
    "t_brick": _t_brick,
    "l_brick": _l_brick,
    "bridge": _bridge,
    "box_union": _box_union,
}


def make_object(family: str, seed: int, name: str | None = None) -> GraspObject:
    """One random instance of `family` (one of FAMILIES), reproducible from `seed`."""
    if family not in _BUILDERS:
        raise ValueError(f"unknown object family '{family}'; choose from {', '.join(FAMILIES)}")
    rng = np.random.default_rng(seed)
    parts = [ConvexPart.from_vertices(v) for v in _BUILDERS[family](rng)]
    return finalize(name or f"{family}_{seed}", family, parts, rng.uniform(0.1, 0.5))


def finalize(name: str, family: str, parts: list[ConvexPart], mass: float) -> GraspObject:
    """Shift parts so the origin is the volume-weighted centre of mass; compute extents."""
    meshes = [p.mesh() for p in parts]
    vol = np.array([m.volume for m in meshes])
    com = (np.array([m.center_mass for m in meshes]) * vol[:, None]).sum(0) / vol.sum()
    parts = tuple(p.translated(-com) for p in parts)
    v = np.concatenate([p.vertices for p in parts])
    return GraspObject(name, family, parts, float(mass), v.max(0) - v.min(0))


def from_trimesh_parts(name: str, meshes: list[trimesh.Trimesh], mass: float) -> GraspObject:
    """Object from convex part meshes already in the object frame (kept, not re-centred)."""
    parts = tuple(ConvexPart.from_vertices(np.asarray(m.vertices)) for m in meshes)
    v = np.concatenate([p.vertices for p in parts])
    return GraspObject(name, "task", parts, float(mass), v.max(0) - v.min(0))


def task_objects(names) -> list[tuple[str, GraspObject, np.ndarray]]:
    """Built-in task objects from twin.task (convex parts in the body frame) and clouds."""
    from twin.task import load_task

    out = []
    for name in names:
        task = load_task(name)
        obj = from_trimesh_parts(name, task.object_parts(), task.object_mass)
        cloud, _ = obj.sample_surface(2048, np.random.default_rng(0))
        out.append((name, obj, cloud))
    return out


def make_family_set(n: int, seed: int, prefix: str = "obj") -> list[GraspObject]:
    """n instances cycling over FAMILIES with per-instance seeds derived from `seed`."""
    ss = np.random.SeedSequence(seed).generate_state(n)
    return [
        make_object(FAMILIES[i % len(FAMILIES)], int(ss[i]), f"{prefix}{i:03d}_{FAMILIES[i % 10]}")
        for i in range(n)
    ]
