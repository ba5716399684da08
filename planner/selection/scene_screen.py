"""The screen and the exact per-grasp checks of the scene-aware selection: sphere and
primitive-fixture clearance, IK existence, a coarse arm-link check, then
TupleFilter.pick_check / place_check on the best survivors.

A mixin of planner.selection.scene.SceneSelection (its state is set up there)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import torch

from planner.handoff import pre_poses
from planner.kinematics.fk import fk_dh_frames_torch
from planner.selection.energies import sphere_centres
from planner.selection.filter import GraspCheck
from planner.selection.geomsdf import grippers_overlap
from planner.selection.sampler import SceneConfig
from planner.selection.scene_base import (
    FINGER_MARGIN,
    FINGER_TOL,
    GRIPPER_GAP,
    LINK_RADIUS,
    GraspPool,
)


class GraspScreen:
    """Steps 2 and 3 of the scene mode: the cheap screen, then exact checks per grasp."""

    def sdf_clearance(self, T: np.ndarray) -> np.ndarray:
        """Least sphere clearance [m] (n,) of the gripper + wrist at world poses T (n, 4, 4)."""
        S = self.ctx.spheres
        c = sphere_centres(torch.as_tensor(T, dtype=torch.float32), S)
        return (self.sdf(c) - S[:, 3]).amin(-1).numpy()

    def link_clearance(self, arm: str, q: np.ndarray) -> np.ndarray:
        """Least clearance [m] (n, 8) of coarse spheres on the elbow and wrist frames of IK
        branches q (n, 8, 6) of arm to the scene SDF."""
        fr = fk_dh_frames_torch(torch.as_tensor(q, dtype=torch.float32))
        Tw = torch.as_tensor(np.linalg.inv(self.T_base_world[arm]), dtype=torch.float32)
        pts = [f[..., :3, 3] for f in fr[2:6]]
        pts += [(pts[i] + pts[i + 1]) / 2 for i in range(3)]
        p = torch.stack(pts, -2)  # (n, 8, k, 3) base frame
        pw = p @ Tw[:3, :3].T + Tw[:3, 3]
        return (self.sdf(pw) - LINK_RADIUS).amin(-1).numpy()

    def screen(self, use: str, T: np.ndarray, arms, sc: SceneConfig, counts: Counter) -> dict:
        """arm -> indices of proposals T (n, 4, 4) that pass the cheap screen for that arm."""
        f = self.s.filter
        pp = pre_poses({"pk": T, "ho": T, "rg": T, "pl": T}, self.s.motion)
        T_pre = pp["prepick"] if use == "pick" else pp["preplace"]
        clr = np.minimum(self.sdf_clearance(T), self.sdf_clearance(T_pre))
        G = np.linalg.inv(self.T_obj[use]) @ T
        fclr = self.finger_clearance(torch.as_tensor(G, dtype=torch.float32), use).numpy()
        fingers = fclr < -FINGER_TOL
        counts[f"{use}_fingers"] += int(fingers.sum())
        # closed fingers that only just clear go after the clear grasps
        clr = np.where(fclr < FINGER_MARGIN, np.minimum(clr, fclr), clr)
        self.clearance[use] = clr
        free = (clr > -sc.screen_tol) & ~fingers
        counts[f"{use}_sdf"] += int((~free & ~fingers).sum())
        out = {}
        for arm in arms:
            idx = np.flatnonzero(free)
            sol = f._ik(arm, T[idx])
            sol_pre = f._ik(arm, T_pre[idx])
            reach = sol.ok.any(1) & sol_pre.ok.any(1)
            counts[f"{use}_{arm}_ik"] += int((~reach).sum())
            # of those: no IK at the grasp itself, or only at its pre-pose (the reason tells)
            counts[f"{use}_{arm}_ik_grasp"] += int((~sol.ok.any(1)).sum())
            idx, q, ok = idx[reach], sol.q[reach], sol.ok[reach]
            lc = self.link_clearance(arm, q) if len(idx) else np.zeros((0, 8))
            link_ok = ((lc > -sc.screen_tol) & ok).any(1)
            counts[f"{use}_{arm}_link"] += int((~link_ok).sum())
            out[arm] = idx[link_ok]
        return out

    def unblocked(self, use: str, G: np.ndarray, idx: np.ndarray, n: int, counts) -> np.ndarray:
        """The first n of candidates idx (into object-frame grasps G (P, 4, 4), clearest
        first) whose open gripper clears the primitive fixtures at the grasp and the pre-pose
        (gripper_clearance, 1 cm points), taken in chunks of n (at most 3): the voxel
        screen passes palms through 2 cm table legs, and those took every exact check of a
        cubby's picks. The rest count as `<use>_gripper`."""
        out = []
        for start in range(0, min(len(idx), 3 * n), n):
            chunk = idx[start : start + n]
            T = self.T_obj[use] @ G[chunk]
            pp = pre_poses({"pk": T, "ho": T, "rg": T, "pl": T}, self.s.motion)
            T_pre = pp["prepick"] if use == "pick" else pp["preplace"]
            g = self.gripper_clearance(torch.as_tensor(G[chunk]), use, T_pre).numpy()
            blocked = g < -FINGER_TOL
            counts[f"{use}_gripper"] += int(blocked.sum())
            self.clearance[use][chunk] = np.minimum(self.clearance[use][chunk], g)
            out.extend(chunk[~blocked].tolist())
            if len(out) >= n:
                break
        return np.asarray(out[:n], int)

    def compatible(self, G: np.ndarray, partners, limit: int = 256) -> np.ndarray:
        """Whether each object-frame grasp G (n, 4, 4), closed on the object, clears at
        least one of the other use's feasible grasps partners = (G (m, 4, 4), widths (m,))
        (at most `limit` of them, the first): pairs whose grippers overlap fail at every
        handover (grippers_overlap), whatever the arms do."""
        Gq, wq = partners
        Gq, wq = Gq[:limit], wq[:limit]
        n, m = len(G), len(Gq)
        if not n or not m:
            return np.zeros(n, bool)
        span, _ = self._span(torch.as_tensor(G, dtype=torch.float32))
        w = np.minimum(2 * span.numpy(), self.s.filter.stroke)
        hit = grippers_overlap(np.repeat(G, m, 0), np.repeat(w, m), np.tile(Gq, (n, 1, 1)),
                               np.tile(wq, n), margin=GRIPPER_GAP)  # fmt: skip
        return ~hit.reshape(n, m).all(1)

    def check_grasps(self, use, arm, T, idx, conf, G, pool: GraspPool, sc, counts, boost=1,
                     partners=None, direct=False):  # fmt: skip
        """Exact pick/place checks of screened grasps idx for arm, until `keep` pass (at most
        2 keep x boost checked); the passing ones join the pool. partners: the other use's
        feasible grasps when every pair so far had overlapping grippers; the grasps that
        clear one of them are checked first. direct: places without a free pre-place and
        retreat may pass (TupleFilter.place_check)."""
        f = self.s.filter
        other = next(a for a in self.cell_roles if a != arm)
        # the clear ones (screen_clearance) first, by confidence; then the rest by clearance
        clr = self.clearance[use][idx]
        clear = clr >= sc.screen_clearance
        keys = [-np.where(clear, conf[idx], clr), ~clear]
        if partners is not None and len(idx):
            ok = self.compatible(G[idx], partners)
            counts[f"{use}_compatible"] += int(ok.sum())
            keys.append(~ok)
        idx = idx[np.lexsort(keys)][: 2 * sc.keep * boost]
        if not len(idx):
            return
        sols = f.pick_ik(arm, T[idx]) if use == "pick" else f.place_ik(arm, T[idx])
        found = 0
        for j, i in enumerate(idx):
            if found == sc.keep:
                break
            if use == "pick":
                chk: GraspCheck = f.pick_check(arm, other, j, sols, T[i])
            else:
                chk = f.place_check(arm, other, j, sols, T[i], direct=direct)
            if not chk.ok:
                counts[f"{use}_{arm}_{chk.lost}"] += 1
                continue
            counts[f"{use}_{arm}_ok"] += 1
            found += 1
            pool.G.append(G[i])
            pool.T.append(T[i])
            pool.conf.append(float(conf[i]))
            pool.check.append(chk)
