"""Grasp proposals of the scene-aware selection: the prior steered by a cheap screen energy,
geometric candidates where the prior finds nothing, and the corrections applied to every
proposal (centred between the pads, raised off a support, rolled about the closing axis).

A mixin of planner.selection.scene.SceneSelection (its state is set up there)."""

from __future__ import annotations

import math

import numpy as np
import torch

from planner.handoff import pre_poses
from planner.selection.energies import EnergyParams, object_penetration, sphere_centres
from planner.selection.resample import Particles
from planner.selection.sampler import SceneConfig
from planner.selection.scene_base import FINGER_MARGIN, GEOMETRIC_CONE_DEG, SCREEN_MARGIN, USES
from twin.gripper import gripper_geometry
from twin.poses import rot_about


class GraspProposals:
    """Step 1 of the scene mode: proposals, steered and corrected."""

    def screen_energy(self, G: torch.Tensor, use: str) -> torch.Tensor:
        """Cheap energy (n,) of object-frame grasps G (n, 4, 4) as picks (object at T_init)
        or places (at T_target): gripper + wrist sphere penetration of the scene SDF at the
        grasp and 10 cm back along its approach (the pre-pose), squared in units of the 1 cm
        margin, plus the gripper's (pads excepted) penetration of the object itself (else
        steering out of the table steers into the object), plus the closed fingers' depth in
        a primitive fixture (finger_clearance; not differentiated)."""
        S = self.ctx.spheres
        T = (self.ctx.T_init if use == "pick" else self.ctx.T_target) @ G
        back = T.clone()
        back[:, :3, 3] = T[:, :3, 3] - self.s.motion.pregrasp_offset * T[:, :3, 2]
        e = object_penetration(self.ctx, G, self.params) + self.fit_energy(G)
        fc = self.finger_clearance(G, use, points="coarse")
        e = e + (torch.relu(FINGER_MARGIN - fc) / 0.01).pow(2)

        for P in (T, back):
            d = self.sdf(sphere_centres(P, S)) - S[:, 3]
            e = e + (torch.relu(SCREEN_MARGIN - d) / 0.01).pow(2).sum(-1)
        return e

    params = EnergyParams()

    def _span(self, G: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(half the object span between the pads (n,), whether the pads close on anything
        (n,)) for grasps G (n, 4, 4, object frame), from the object cloud."""
        g = gripper_geometry()
        Ginv = torch.linalg.inv(G.detach())
        # the cloud in each grasp frame laid out (n, 3, M): per-coordinate planes
        Pg = (Ginv[:, :3, :3] @ self.P_obj.T).add_(Ginv[:, :3, 3, None])
        hy, hz = float(g.pad_half_size[1]), float(g.pad_half_size[2])
        inside = (Pg[:, 1].abs() <= hy) & ((Pg[:, 2] - g.pad_center_z).abs() <= hz)
        span = Pg[:, 0].abs().masked_fill_(~inside, 0.0).amax(-1)
        return span, inside.any(-1)

    def fit_energy(self, G: torch.Tensor) -> torch.Tensor:
        """4 (n,) for grasps G (n, 4, 4, object frame) whose pads close on nothing or whose
        object span between the pads exceeds the stroke (the labels' `miss` / `too_wide`),
        else 0: the SDF energy alone steers the cup's picks onto grasps across its rim."""
        span, hit = self._span(G)
        bad = ~hit | (2 * span > gripper_geometry().stroke - 0.005)
        return 4.0 * bad.to(G.dtype)

    def finger_clearance(
        self, G: torch.Tensor, use: str, points: str = "fine", w: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Least distance [m] (n,) of the fingers, closed on the object, to the primitive
        fixtures (negative: inside one) for object-frame grasps G (n, 4, 4) where they
        close (`T_close[use]`): a fingertip under a plate's edge at the pick, or into the
        target's support at the place, reads below zero. w: the closed widths (n,) when
        known (else from the object cloud)."""
        G = G.detach().to(torch.float32)
        if w is None:
            span, _ = self._span(G)
            w = (2 * span).clamp(max=gripper_geometry().stroke)
        fp, side = self.fingers[points]
        T = self.T_close[use] @ G
        return self._clearance(use, T, fp, side[None] * w[:, None] / 2)

    def _clearance(self, use: str, T: torch.Tensor, pts: torch.Tensor, dx: torch.Tensor):
        """Least primitive-fixture distance (n,) of gripper-frame points pts (K, 3), shifted
        by dx (n, K) along the closing axis, at world poses T (n, 4, 4): computed as
        coordinate rows R pts + dx R[:, 0] + t (n, 3, K), the layout PrimitiveSDF works in."""
        R = T[:, :3, :3]
        pw = (R @ pts.T).addcmul_(R[:, :, 0, None], dx[:, None, :]).add_(T[:, :3, 3, None])
        X = pw.permute(1, 0, 2).reshape(3, -1)
        return self.prim[use].planes(X).view(len(T), len(pts)).amin(-1)

    def gripper_clearance(
        self, G: torch.Tensor, use: str, T_pre, points: str = "fine"
    ) -> torch.Tensor:
        """Least distance [m] (n,) of the whole gripper (palm, and fingers open at the
        pre-grasp width) to the primitive fixtures, at the grasp pose of object-frame grasps
        G (n, 4, 4) and at their pre-poses T_pre (n, 4, 4, world): the exact check's open-
        gripper state. The 2 cm voxel grid reads a 2 cm table leg or a 12 mm wall as a
        blur, and the palms that hit one took every exact check of a cubby pick."""
        G = G.detach().to(torch.float32)
        span, _ = self._span(G)
        c = self.s.motion
        w = (2 * span + c.pregrasp_clearance).clamp(max=self.s.filter.stroke)
        gp, side = self.gripper_pts[points]
        dx = side[None] * w[:, None] / 2
        T = torch.as_tensor(self.T_obj[use], dtype=torch.float32) @ G
        T_pre = torch.as_tensor(T_pre, dtype=torch.float32)
        return torch.minimum(self._clearance(use, T, gp, dx), self._clearance(use, T_pre, gp, dx))

    def propose(self, sc: SceneConfig, seed: int, sizes=None) -> tuple[torch.Tensor, dict]:
        """(P + Q, 9) grasp vectors: rows 0..P-1 steered as picks, P..P+Q-1 as places;
        sizes (P, Q), both sc.proposals by default."""
        prior, feats = self.s.prior, self.s.sampler.feats
        sch = prior.scheduler
        sizes = tuple(sizes or (sc.proposals, sc.proposals))
        off = (0, sizes[0], sizes[0] + sizes[1])
        span = [slice(off[u], off[u + 1]) for u in range(2)]
        gen = torch.Generator().manual_seed(int(seed))
        x = torch.randn(off[2], prior.dim, generator=gen)
        pops = ([Particles(n, sc.resample, gen) for n in sizes]
                if sc.resample is not None else None)  # fmt: skip
        stats = {"resampled": 0, "degenerate": 0}
        with torch.no_grad():
            for t in sch.timesteps:
                a, ab, sig = sch.alpha[t], sch.alpha_bar[t], sch.sigma[t]
                eps = prior.eps(x, t, feats)
                mu = (x - (1 - a) / math.sqrt(1 - ab) * eps) / math.sqrt(a)
                start = sc.resample.start if sc.resample is not None else 0
                if t <= max(start, 1) and (sc.guide_step > 0 or pops is not None):
                    x0 = ((x - math.sqrt(1 - ab) * eps) / math.sqrt(ab)).detach()
                    with torch.set_grad_enabled(sc.guide_step > 0):
                        x0.requires_grad_(sc.guide_step > 0)
                        G = prior.to_pose(x0, feats)
                        E = torch.cat([self.screen_energy(G[span[u]], USES[u])
                                       for u in range(2)])  # fmt: skip
                        g = torch.autograd.grad(E.sum(), [x0])[0] if sc.guide_step > 0 else None
                    if sc.guide_step > 0:
                        g = torch.nan_to_num(g) * sc.guide_step
                        n = g.norm(dim=-1, keepdim=True)
                        mu = mu - g * torch.clamp(0.1 / n.clamp_min(1e-12), max=1.0)
                    if pops is not None and t <= start:
                        for u, pop in enumerate(pops):
                            idx = pop.step(E[span[u]])
                            if idx is not None:
                                mu[span[u]] = mu[span[u]][idx]
                z = torch.randn(off[2], prior.dim, generator=gen) if t > 1 else torch.zeros_like(x)
                x = mu + sig * sc.noise_scale * z
            x = prior.refine_x(x, feats, sc.refine_steps)
        if pops is not None:
            stats = {"resampled": sum(p.resampled for p in pops),
                     "degenerate": sum(p.degenerate for p in pops)}  # fmt: skip
        return x, stats

    def add_geometric(self, G64, rows, starved, n, seed, counts):
        """The batch's object-frame grasps G64 with n antipodal candidates appended per
        starved use (rows: use -> its rows in G64, extended). -> (G64, rows)"""
        from planner.grasp.labels import antipodal_candidates

        rng = np.random.default_rng([int(seed), 1])
        parts, rows = [G64], dict(rows)
        at = len(G64)
        for u in USES:
            if not starved[u]:
                continue
            Gg = antipodal_candidates(self.s.labeler.obj, n, rng, cone_deg=GEOMETRIC_CONE_DEG)
            parts.append(Gg)
            rows[u] = np.concatenate([rows[u], at + np.arange(len(Gg))])
            at += len(Gg)
            counts[f"{u}_geometric"] += len(Gg)
        return np.concatenate(parts), rows

    def centre(self, G: np.ndarray) -> tuple[np.ndarray, int]:
        """Grasps G (n, 4, 4, object frame) moved along their closing axis so the object's
        middle between the pads is at the grasp centre: a parallel gripper closing off
        centre pushes the object across its support by the offset (and turns it), so the
        place lands that far off (20-30 mm on suite tasks). -> (grasps, how many moved by
        more than 1 mm)."""
        res = self.centre_labeler._lines(G)
        off = np.where(np.isin(res["reason"], self._no_contact), 0.0, res["centre_offset"])
        G = G.copy()
        G[:, :3, 3] += off[:, None] * G[:, :3, 0]
        return G, int((np.abs(off) > 0.001).sum())

    def raise_fingers(self, G: np.ndarray, use: str, rounds: int = 2) -> tuple[np.ndarray, int]:
        """Grasps G (n, 4, 4, object frame) whose closed fingers reach into the support
        (finger_clearance < FINGER_MARGIN: pads taller than a flat object sitting on a plate
        or the table) moved up, in the world, until they clear it, where the pads still close
        on the object (else left as they are: the screen rejects them). -> (grasps, how many
        were moved)."""
        G = G.copy()
        up = self.T_obj[use][:3, :3].T @ np.array([0.0, 0.0, 1.0])  # world up, object frame
        moved = np.zeros(len(G), bool)
        for _ in range(rounds):
            Gt = torch.as_tensor(G, dtype=torch.float32)
            clr = self.finger_clearance(Gt, use).numpy()
            low = clr < FINGER_MARGIN
            if not low.any():
                break
            Gn = G[low].copy()
            Gn[:, :3, 3] += (FINGER_MARGIN + 0.001 - clr[low])[:, None] * up
            _, hit = self._span(torch.as_tensor(Gn, dtype=torch.float32))
            ok = hit.numpy() & (clr[low] > -0.03)  # at most 3 cm: a deeper one is another grasp
            idx = np.flatnonzero(low)[ok]
            G[idx] = Gn[ok]
            moved[idx] = True
        return G, int(moved.sum())

    def quick_clearance(self, G: np.ndarray, use: str, w=None) -> np.ndarray:
        """Cheap clearance [m] (n,) of object-frame grasps G (n, 4, 4) as `use`: the gripper
        and wrist spheres in the voxel SDF at the grasp and its pre-pose, and the closed
        fingers (coarse points, closed to widths w (n,) when given) in the primitive
        fixtures."""
        T = self.T_obj[use] @ G
        pp = pre_poses({"pk": T, "ho": T, "rg": T, "pl": T}, self.s.motion)
        T_pre = pp["prepick"] if use == "pick" else pp["preplace"]
        fc = self.finger_clearance(torch.as_tensor(G), use, points="coarse", w=w).numpy()
        return np.minimum(np.minimum(self.sdf_clearance(T), self.sdf_clearance(T_pre)), fc)

    def roll(self, G: np.ndarray, use: str, sc: SceneConfig) -> tuple[np.ndarray, int]:
        """Grasps G (n, 4, 4, object frame) that do not clear the scene (quick_clearance
        under sc.screen_clearance) turned about their closing axis through the pads' centre
        to the clearest of sc.rolls angles: the pads keep their contacts on the object, the
        approach (and so the palm, the wrist and the arm) swings round. Under a cubby's
        ceiling between its legs, 43 of 1536 proposed picks cleared the open gripper as
        proposed and 182 at one of 12 angles (exactly feasible for an arm: 0 -> 44).
        -> (grasps, how many were turned)."""
        if sc.rolls <= 1 or not len(G):
            return G, 0
        span, _ = self._span(torch.as_tensor(G, dtype=torch.float32))
        w = (2 * span).clamp(max=gripper_geometry().stroke)
        clr = self.quick_clearance(G, use, w)
        low = np.flatnonzero(clr < sc.screen_clearance)
        if not len(low):
            return G, 0
        K = sc.rolls
        th = np.arange(1, K) * (2 * np.pi / K)
        Tr = np.tile(np.eye(4), (K - 1, 1, 1))
        Tr[:, :3, :3] = rot_about(np.array([1.0, 0.0, 0.0]), th)
        c = np.array([0.0, 0.0, gripper_geometry().pad_center_z])
        Tr[:, :3, 3] = c - Tr[:, :3, :3] @ c
        GR = G[low][:, None] @ Tr[None]  # (m, K - 1, 4, 4)
        # the pads turn about the closing axis on the same contacts: the same widths
        wr = w[torch.as_tensor(low)].repeat_interleave(K - 1)
        cr = self.quick_clearance(GR.reshape(-1, 4, 4), use, wr).reshape(len(low), K - 1)
        best = cr.argmax(1)
        better = cr[np.arange(len(low)), best] > clr[low] + 1e-4
        G = G.copy()
        G[low[better]] = GR[np.flatnonzero(better), best[better]]
        return G, int(better.sum())
