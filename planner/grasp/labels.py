"""Geometric grasp labels: pad closing along exact lines, friction cone, contact area, collision.

A grasp is T_obj_grasp (4x4), grasp frame of docs/frames.md §3 (origin at the gripper base, +z
approach, +x closing). The check closes both pads along a grid of lines through the pad faces
(parallel to +x), intersected exactly with the convex parts (half-spaces) and binned at 1 mm:

1. each pad stops at the first material it meets coming inward: the material containing the
   TCP (a wall pinched between the pads) or the nearest material on each side of it;
2. both pads must touch (else `miss`), fit the stroke with clearance and sweep freely from the
   pre-grasp opening (TCP-centred, contact + 2 x 10 mm, capped at the stroke);
3. the mean contact normal on each pad lies within the friction cone (mu = 0.5) of +-x;
4. at least `min_ca` of each pad face lies within 3 mm of the surface when closed;
5. the full gripper collision geometry (MuJoCo, exact convex collision) does not penetrate the
   object at the pre-grasp opening, during the closing sweep, nor (pads excepted) when closed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.gripper import gripper_geometry

from .objects import GraspObject
from .scene import GraspScene, build_scene

REASONS = ("ok", "miss", "too_wide", "sweep", "friction", "contact_area", "off_centre", "collision")
BIN = 0.001  #: [m] line binning along the closing axis
CLEARANCE = 0.01  #: [m] pre-grasp clearance per side
CA_TOL = 0.003  #: [m] pad-to-surface distance counted as contact (CA %, docs/metrics.md §1)


@dataclass(frozen=True)
class LabelConfig:
    mu: float = 0.5  #: friction coefficient of the cone test
    min_ca: float = 0.1  #: minimum contact area fraction per pad
    max_off_centre: float = 0.02  #: [m] |object shift on closing| allowed
    min_width: float = 0.003  #: [m] minimum contact width
    n_y: int = 5  #: lines across the pad width
    n_z: int = 9  #: lines along the pad height


@dataclass(frozen=True)
class GraspLabels:
    """Per-grasp results, all (G,)."""

    ok: np.ndarray  #: bool, geometric success
    reason: np.ndarray  #: int index into REASONS (first failed test)
    width_pre: np.ndarray  #: [m] pre-grasp opening
    width_contact: np.ndarray  #: [m] opening when both pads touch
    contact_area: np.ndarray  #: min over pads of the pad-face fraction within 3 mm
    cos_cone: np.ndarray  #: min over pads of cos(contact normal, closing axis)
    #: [m] where the middle between the two contacts lies along the closing axis: closing
    #: pushes the object by this much (the grasp moved by it along x closes without a push)
    centre_offset: np.ndarray
    #: [m] (G, 3) the contact patches' centroid in the grasp frame (both pads' mean; the pad
    #: centre where no line touches), where the closing axis holds the object
    patch_centre: np.ndarray
    #: [m] min over pads of the patch lines' mean distance from their pad's centroid: the
    #: lever the pads' friction resists a turn about the closing axis with (0: one point)
    patch_lever: np.ndarray


def _pad_lines(cfg: LabelConfig) -> np.ndarray:
    """(L, 3) line origins (x = 0) in the grasp frame, covering the pad faces."""
    g = gripper_geometry()
    hy, hz = g.pad_half_size[1], g.pad_half_size[2]
    ys = hy * np.linspace(-0.9, 0.9, cfg.n_y)
    zs = g.pad_center_z + hz * np.linspace(-0.95, 0.95, cfg.n_z)
    yy, zz = np.meshgrid(ys, zs, indexing="ij")
    return np.stack([np.zeros(yy.size), yy.ravel(), zz.ravel()], axis=1)


def _patch_geometry(lines: np.ndarray, *patches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(G, 3) centroid of the pads' contact lines (grasp frame; mean over pads) and (G,) min
    over pads of the lines' mean distance from their pad's centroid, from (G, L) patches."""
    yz = lines[:, 1:]  # (L, 2)
    cents, levers = [], []
    for p in patches:
        n = p.sum(1, keepdims=True)
        c = np.where(n > 0, p @ yz / np.maximum(n, 1), yz.mean(0))  # (G, 2)
        r = np.linalg.norm(yz[None] - c[:, None], axis=-1)  # (G, L)
        levers.append(np.where(n[:, 0] > 0, (p * r).sum(1) / np.maximum(n[:, 0], 1), 0.0))
        cents.append(c)
    c = np.mean(cents, axis=0)
    return np.concatenate([np.zeros((len(c), 1)), c], axis=1), np.minimum.reduce(levers)


def line_intervals(
    A: np.ndarray, b: np.ndarray, o: np.ndarray, d: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Intersect lines o + s d with convex parts {A x <= b}.

    A (K, F, 3), b (K, F), o (G, L, 3), d (G, 3). Returns s_in, s_out (G, L, K) (empty where
    s_in > s_out) and the entry/exit face indices (G, L, K).
    """
    Ad = np.einsum("kfc,gc->gkf", A, d)[:, None]  # (G,1,K,F)
    r = b[None, None] - np.einsum("kfc,glc->glkf", A, o)  # (G,L,K,F)
    eps = 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        q = r / Ad
    pos, neg = Ad > eps, Ad < -eps
    s_out_f = np.where(pos, q, np.inf)
    s_in_f = np.where(neg, q, -np.inf)
    blocked = ((~pos & ~neg) & (r < 0)).any(-1)
    fo, fi = s_out_f.argmin(-1), s_in_f.argmax(-1)
    s_out = np.take_along_axis(s_out_f, fo[..., None], -1)[..., 0]
    s_in = np.take_along_axis(s_in_f, fi[..., None], -1)[..., 0]
    s_in = np.where(blocked, np.inf, s_in)
    return s_in, s_out, fi, fo


def _occupancy(s_in: np.ndarray, s_out: np.ndarray, valid: np.ndarray, xb: np.ndarray):
    """(G, L, NB) whether bin centre xb[j] (ascending) lies in some valid interval
    [s_in, s_out] (G, L, K) of the line: each interval covers the bins from the first with
    xb >= s_in to the last with xb <= s_out (the same comparisons, by binary search), marked
    as +1 / -1 at its ends and summed along the bins (~6x faster than comparing every bin
    with every interval)."""
    G, L, K = s_in.shape
    n1 = len(xb) + 1
    lo = np.searchsorted(xb, s_in, "left")
    hi = np.searchsorted(xb, s_out, "right")
    m = valid & (lo < hi)
    row = np.broadcast_to(np.arange(G * L).reshape(G, L, 1) * n1, s_in.shape)[m]
    size = G * L * n1
    w = np.bincount(row + lo[m], minlength=size) - np.bincount(row + hi[m], minlength=size)
    return np.cumsum(w.reshape(G, L, n1), axis=-1)[..., :-1] > 0


def _first(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the first True per row and whether there is one. mask (G, N)."""
    return mask.argmax(1), mask.any(1)


class GraspLabeler:
    """Geometric labels for one object (builds its half-spaces and MuJoCo scene once)."""

    def __init__(self, obj: GraspObject, cfg: LabelConfig | None = None):
        self.obj = obj
        self.cfg = cfg or LabelConfig()
        self.geo = gripper_geometry()
        self.A, self.b = obj.halfspaces()
        self.lines = _pad_lines(self.cfg)
        half = self.geo.stroke / 2 + self.geo.pad_half_size[0] * 2 + 0.004
        nb = int(np.ceil(half / BIN))
        self.xb = np.arange(-nb, nb + 1) * BIN  # bin centres along x [m]
        self.scene: GraspScene | None = None

    def label(self, T: np.ndarray, chunk: int = 48) -> GraspLabels:
        """Labels for grasps T (G, 4, 4) in the object frame."""
        T = np.asarray(T, float).reshape(-1, 4, 4)
        outs = [self._lines(T[i : i + chunk]) for i in range(0, len(T), chunk)]
        res = {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}
        reason = res["reason"]
        todo = np.flatnonzero(reason == 0)
        for i in todo:
            if self._collides(T[i], res["width_pre"][i], res["width_contact"][i]):
                reason[i] = REASONS.index("collision")
        return GraspLabels(ok=reason == 0, **res)

    def penetration_miss(self, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fast geometric check (G,) bool pair for grasps T (G, 4, 4).

        penetrates: the gripper at the pre-grasp opening, or (pads excepted) closed on the
        object, intersects it, or the object does not fit the stroke. misses: a pad closes on
        nothing (no material between the pads).
        """
        T = np.asarray(T, float).reshape(-1, 4, 4)
        res = [self._lines(T[i : i + 48]) for i in range(0, len(T), 48)]
        reason = np.concatenate([r["reason"] for r in res])
        w_pre = np.concatenate([r["width_pre"] for r in res])
        w_c = np.concatenate([r["width_contact"] for r in res])
        miss = reason == REASONS.index("miss")
        pen = reason == REASONS.index("too_wide")
        for i in np.flatnonzero(~miss & ~pen):
            pen[i] = self._collides(T[i], w_pre[i], w_c[i], sweep=False)
        return pen, miss

    # -- line test -----------------------------------------------------------------------
    def _lines(self, T: np.ndarray) -> dict:
        cfg, geo, xb = self.cfg, self.geo, self.xb
        R, t = T[:, :3, :3], T[:, :3, 3]
        d = R[:, :, 0]  # closing axis in the object frame (G,3)
        o = np.einsum("gij,lj->gli", R, self.lines) + t[:, None]
        s_in, s_out, fi, fo = line_intervals(self.A, self.b, o, d)
        valid = s_in <= s_out  # (G,L,K)
        occ = _occupancy(s_in, s_out, valid, xb)  # (G,L,NB)
        S = occ.any(1)  # (G,NB)
        G, nb = S.shape
        c = nb // 2
        reason = np.zeros(G, int)
        idx = np.arange(nb - c)

        def contact(arr):
            inc = arr[:, 0]
            j1, has1 = _first(arr)
            j1 = np.where(inc, 0, j1)
            after = (~arr) & (idx[None] >= j1[:, None])
            j2, has2 = _first(after)
            return j2, has1, has2

        jr, hr1, hr2 = contact(S[:, c:])
        jl, hl1, hl2 = contact(S[:, c::-1])
        x_r = xb[c + np.minimum(jr, nb - c - 1)] - BIN / 2
        x_l = xb[c - np.minimum(jl, c)] + BIN / 2
        reason[~(hr1 & hl1)] = REASONS.index("miss")
        fits = hr2 & hl2 & (np.maximum(x_r, -x_l) + 0.003 <= geo.stroke / 2)
        reason[(reason == 0) & ~fits] = REASONS.index("too_wide")
        w_contact = x_r - x_l
        reason[(reason == 0) & (w_contact < cfg.min_width)] = REASONS.index("miss")
        w_pre = np.minimum(geo.stroke, 2 * (np.maximum(x_r, -x_l) + CLEARANCE))
        # sweep: no material between each contact and the open pad's back face
        reach = w_pre / 2 + 2 * geo.pad_half_size[0]
        sw_r = (xb[None] > x_r[:, None] + BIN / 2) & (xb[None] <= reach[:, None])
        sw_l = (xb[None] < x_l[:, None] - BIN / 2) & (xb[None] >= -reach[:, None])
        blocked = ((sw_r | sw_l) & S).any(1)
        reason[(reason == 0) & blocked] = REASONS.index("sweep")
        # contact patches and normals
        near_r = (xb[None] >= x_r[:, None] - CA_TOL) & (xb[None] <= x_r[:, None])
        near_l = (xb[None] <= x_l[:, None] + CA_TOL) & (xb[None] >= x_l[:, None])
        patch_r = (occ & near_r[:, None]).any(-1)  # (G,L)
        patch_l = (occ & near_l[:, None]).any(-1)
        ca = np.minimum(patch_r.mean(1), patch_l.mean(1))
        centre, lever = _patch_geometry(self.lines, patch_r, patch_l)
        An = self.A  # (K,F,3)
        kk = np.arange(An.shape[0])[None, None]
        n_out = An[kk, fo]  # (G,L,K,3) exit-face normals
        n_in = An[kk, fi]
        sel_r = valid & (np.abs(s_out - x_r[:, None, None]) <= CA_TOL + BIN) & patch_r[..., None]
        sel_l = valid & (np.abs(s_in - x_l[:, None, None]) <= CA_TOL + BIN) & patch_l[..., None]
        nr = (n_out * sel_r[..., None]).sum((1, 2))
        nl = (n_in * sel_l[..., None]).sum((1, 2))
        cr = np.einsum("gc,gc->g", nr, d) / np.maximum(np.linalg.norm(nr, axis=1), 1e-12)
        cl = -np.einsum("gc,gc->g", nl, d) / np.maximum(np.linalg.norm(nl, axis=1), 1e-12)
        cos_cone = np.minimum(cr, cl)
        cos_mu = 1.0 / np.sqrt(1.0 + cfg.mu**2)
        reason[(reason == 0) & (cos_cone < cos_mu)] = REASONS.index("friction")
        reason[(reason == 0) & (ca < cfg.min_ca)] = REASONS.index("contact_area")
        off = np.abs(x_r + x_l) / 2
        reason[(reason == 0) & (off > cfg.max_off_centre)] = REASONS.index("off_centre")
        return {
            "reason": reason,
            "width_pre": w_pre,
            "width_contact": np.maximum(w_contact, 0.0),
            "contact_area": ca,
            "cos_cone": cos_cone,
            "centre_offset": (x_r + x_l) / 2,
            "patch_centre": centre,
            "patch_lever": lever,
        }

    # -- exact collision (MuJoCo) --------------------------------------------------------
    def _collides(self, T: np.ndarray, w_pre: float, w_contact: float, sweep: bool = True) -> bool:
        if self.scene is None:
            self.scene = build_scene(self.obj)
        sc = self.scene
        widths = (w_pre, *np.linspace(w_contact + 0.004, w_pre, 3)) if sweep else (w_pre,)
        for w in widths:
            sc.set_grasp(T, min(w, w_pre))
            _, dist = sc.contacts()
            if (dist < -0.0005).any():
                return True
        sc.set_grasp(T, w_contact)
        geom, dist = sc.contacts()
        bad = ~np.isin(geom, sc.pad_geoms) & (dist < -0.0005)
        return bool(bad.any())


# ----------------------------------------------------------------------------- sampling


def frame_from_axes(x: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """(G,3,3) rotations with column x = x (unit) and z the part of z_hint orthogonal to x."""
    x = x / np.linalg.norm(x, axis=1, keepdims=True)
    z = z_hint - (z_hint * x).sum(1, keepdims=True) * x
    z = z / np.linalg.norm(z, axis=1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def antipodal_candidates(
    obj: GraspObject, n: int, rng: np.random.Generator, cone_deg: float = 20.0
) -> np.ndarray:
    """(n, 4, 4) candidate grasps from surface points and lines into the object.

    For a surface point p1 (normal n1) the closing axis is -n1 tilted by up to `cone_deg`;
    the second contact is the exit of a randomly chosen material interval along that line
    within the stroke; the TCP sits between the contacts (+- 3 mm), the approach axis is
    uniform about the closing axis and the depth is jittered by +- 12 mm.
    """
    geo = gripper_geometry()
    A, b = obj.halfspaces()
    p1, n1 = obj.sample_surface(3 * n, rng)
    tilt = np.deg2rad(cone_deg) * np.sqrt(rng.uniform(size=len(p1)))
    perp = frame_from_axes(-n1, rng.normal(size=(len(p1), 3)))[:, :, 2]
    a = -n1 * np.cos(tilt)[:, None] + perp * np.sin(tilt)[:, None]
    o = (p1 - 1e-4 * a)[:, None]
    s_in, s_out, _, _ = line_intervals(A, b, o, a)
    s_in, s_out = s_in[:, 0], s_out[:, 0]  # (M,K)
    ok = (s_in <= s_out) & (s_out > 0.002) & (s_out < geo.stroke - 0.01)
    has = ok.any(1)
    # pick one candidate exit per line at random
    w = np.where(ok, rng.uniform(size=ok.shape), -1.0)
    k = w.argmax(1)
    s2 = s_out[np.arange(len(k)), k]
    keep = np.flatnonzero(has)[:n]
    p1, a, s2 = p1[keep], a[keep], s2[keep]
    tcp = p1 + a * (s2[:, None] / 2) + rng.uniform(-0.003, 0.003, size=(len(p1), 1)) * a
    R = frame_from_axes(a, rng.normal(size=(len(p1), 3)))
    depth = geo.tcp_z + rng.uniform(-0.012, 0.012, size=len(p1))
    T = np.tile(np.eye(4), (len(p1), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = tcp - R[:, :, 2] * depth[:, None]
    return T
