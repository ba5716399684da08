"""Scene-aware selection (mode `scene`): tuples built from grasps that already fit the scene.

Algorithm 1 of the method pairs N independent 4-pose tuples and lets the scene act only in
the last k steps; on a table, a bin or a shelf most of its pick grasps collide and N tuples
multiply the per-pose failure rates (issue 14). This mode instead:

1. proposes grasps in one batched prior call (`SceneConfig.proposals` rows steered as pick
   candidates at T_init, as many as place candidates at T_target), guided at the
   denoiser's clean-sample prediction by a cheap screen energy (gripper + wrist spheres
   against the scene SDF, at the grasp and its pre-pose) and resampled in proportion to
   exp(-E / tau) between steps (planner.selection.resample, SMC / Feynman-Kac steering);
2. screens them batched before any pairing: sphere clearance to the SDF, analytic IK
   existence at the grasp and its pre-pose per arm, a coarse arm-link check (spheres on
   the IK branches' elbow and wrist frames against the SDF), the grasp labels' fatal
   reasons (pads miss, too wide, penetration) and pad tilt, the discriminator's floor;
3. checks the best `keep` survivors per use and arm exactly, one grasp at a time
   (TupleFilter.pick_check / place_check: the key pose and every pre-pose of the motion);
4. pairs exact-feasible picks and places for both arm roles (holding, receiving): left
   picks and right places, and the reverse (`SceneConfig.roles`), keeps pairs whose
   grippers clear each other on the object, builds handover candidates for each pair (the
   object turned so the holding gripper approaches along d and the receiving one against
   it, at angles about d, in the handover region), screens them (IK, SDF) and checks the
   best one exactly (TupleFilter.tuple_check);
5. repeats with a further batch until `cf_target` tuples are feasible or the time budget
   ends (adaptive budget); ranks the survivors by confidence, the joint travel of the
   configurations motion will plan from, and the role preference.

Its output is a Selection like the method's (key poses, the filter's configurations, the
roles per tuple), so the planning API and motion treat both alike.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from planner.grasp.labels import REASONS
from planner.kinematics.fk import fk_dh_frames_torch
from planner.motion.sequence import pre_poses
from planner.selection.energies import (
    EnergyParams,
    KeyPoseBatch,
    all_terms,
    object_penetration,
    sphere_centres,
)
from planner.selection.filter import STAGES, GraspCheck, l1
from planner.selection.geomsdf import PrimitiveSDF, finger_points, grippers_overlap
from planner.selection.resample import Particles
from planner.selection.sampler import SamplerConfig, SceneConfig
from planner.selection.sdf import build_screen_sdf
from twin.gripper import gripper_geometry

USES = ("pick", "place")
#: why a screened grasp was not good enough (counts `<use>_grasp_<key>`), for the reason line
GRASP_FAULTS = {
    "confidence": "have low confidence",
    "miss": "miss the object",
    "too_wide": "do not fit the gripper stroke",
    "sweep": "sweep a pad through the object",
    "friction": "slip (outside the friction cone)",
    "contact_area": "touch it with a sliver of a pad",
    "off_centre": "push it off centre",
    "collision": "put the gripper into it",
    "tilt": "meet its faces tilted",
}
#: coarse arm-link spheres: radius [m] on DH frames 2..5 (elbow, wrist 1-3) and midpoints
LINK_RADIUS = 0.045
#: [m] clearance the proposals are steered to keep from the scene SDF
SCREEN_MARGIN = 0.01
#: [m] surface-point spacing on the finger boxes for the closed-finger screen
FINGER_SPACING = 0.008
#: [m] point spacing on the whole gripper's boxes for the exact open-gripper screen
GRIPPER_SPACING = 0.01
#: [m] closed fingers deeper than this in a primitive fixture are rejected before pairing
#: (the exact check allows 0.5 mm); those within FINGER_MARGIN of one are checked last
FINGER_TOL = 0.001
FINGER_MARGIN = 0.002
#: [m] the two grippers closed on the object must keep this apart (the exact checker's
#: robot clearance) for a pick / place pair to be paired
GRIPPER_GAP = 0.003
#: [deg] the geometric candidates' closing axes within this of the surface normal (under the
#: max_pad_tilt_deg the labels allow: at 20 deg, 89 of 2000 on a cup passed the labels and the
#: tilt, at 8 deg 260)
GEOMETRIC_CONE_DEG = 8.0


def _np64(T: torch.Tensor) -> np.ndarray:
    from planner.kinematics.pose import orthonormal

    return orthonormal(T.detach().numpy())


def _rot_to(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) taking unit vectors a (N, 3) onto unit vectors b (N, 3)."""
    v = np.cross(a, b)
    c = (a * b).sum(-1)
    s = np.linalg.norm(v, axis=-1)
    K = np.zeros((len(a), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K = K - K.transpose(0, 2, 1)
    f = np.where(s > 1e-9, (1 - c) / np.maximum(s, 1e-12) ** 2, 0.5)
    R = np.eye(3) + K + f[:, None, None] * K @ K
    # opposite vectors: a half turn about any axis normal to a
    opp = (s < 1e-9) & (c < 0)
    if opp.any():
        n = np.cross(a[opp], np.array([1.0, 0.0, 0.0]))
        n[np.linalg.norm(n, axis=1) < 1e-6] = np.cross(a[opp], [0.0, 1.0, 0.0])[
            np.linalg.norm(n, axis=1) < 1e-6
        ]
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        R[opp] = 2 * n[:, :, None] * n[:, None, :] - np.eye(3)
    return R


def _rot_about(d: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) by angles th (N,) about the unit axis d (3,)."""
    K = np.array([[0, -d[2], d[1]], [d[2], 0, -d[0]], [-d[1], d[0], 0]])
    s, c = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


@dataclass
class GraspPool:
    """Exact-feasible grasps of one use and arm: object-frame poses and their checks."""

    G: list = field(default_factory=list)  #: (4, 4) T_obj_grasp
    T: list = field(default_factory=list)  #: (4, 4) world
    conf: list = field(default_factory=list)
    check: list = field(default_factory=list)  #: GraspCheck


class SceneSelection:
    """The `scene` mode on the models and context of a Selector."""

    def __init__(self, selector, clock=time.perf_counter, budget_clock=None):
        """clock: wall time, for the timings and the max_time_s cap; budget_clock: what
        time_budget_s is counted in (default: this process's CPU time, so that a busy
        machine does not cut the batches short: the same seed, the same selection; a test
        passes the same fake clock to both)."""
        self.s = selector
        self.ctx = selector.ctx
        self.clock = clock
        self.budget_clock = budget_clock or (clock if clock is not time.perf_counter
                                             else time.process_time)  # fmt: skip
        cell = self.ctx.scene.cell
        self.cell_roles = (cell.holding_arm, cell.receiving_arm)
        self.base_pos = {a: cell.T_world_base(a)[:3, 3] for a in self.cell_roles}
        self.T_base_world = {a: np.linalg.inv(cell.T_world_base(a)) for a in self.cell_roles}
        # the screen's distance grid: the table plane signed, fixtures (thin walls, plates,
        # posts) unsigned; the context's SDF (the method's energies) signs whole regions
        # beside thin fixtures negative
        per = self.ctx.perception
        lo = np.r_[cell.table_center_xy - cell.table_size_xy / 2 - 0.2, -0.15]
        hi = np.r_[cell.table_center_xy + cell.table_size_xy / 2 + 0.2, 1.2]
        P = per.P_object[np.random.default_rng(0).permutation(len(per.P_object))[:512]]
        self.P_obj = torch.as_tensor(P, dtype=torch.float32)
        self.clearance: dict[str, np.ndarray] = {}  #: use -> screen clearance per proposal
        # the grasp labels' pad test on 3 x 3 lines per pad (not 5 x 9), for centring the
        # proposals between the pads (0.02 s per 384 grasps)
        from planner.grasp.labels import REASONS, GraspLabeler, LabelConfig

        self.centre_labeler = GraspLabeler(selector.labeler.obj, LabelConfig(n_y=3, n_z=3))
        self._no_contact = [REASONS.index(r) for r in ("miss", "too_wide")]
        # the method's fatal label reasons, and a pad contact under the labels' min_ca (10 %
        # of a pad face): centred and raised proposals can end on a sliver of the object,
        # which the twin's physics drops (t_brick: a 2 % pick contact lost the brick); and a
        # pad that has to sweep through material to reach its contact (`sweep`): it meets
        # that material first and shoves the object (t_brick seed 0: a pad closing on the
        # stem met the bar's corner with 75 N, the brick turned in the hand and the closed
        # fingers were then where the receiving gripper came in at the handover)
        self.fatal = [*selector.fatal, REASONS.index("contact_area"), REASONS.index("sweep")]
        self.sdf = build_screen_sdf(per.P_scene, lo, hi, voxel=0.02)
        # exact distances to the primitive fixtures for the closed fingers (mm matter there)
        task = self.ctx.scene.task
        #: use -> the object's pose there (the task's, float64; the context holds float32)
        self.T_obj = dict(zip(USES, (task.T_world_object_init, task.T_world_object_target)))
        self.prim = {u: PrimitiveSDF(self.ctx.scene, near=T[:3, 3]) for u, T in self.T_obj.items()}
        # surface points of the fingers: fine for the screen, coarse for steering proposals
        self.fingers = {}
        for name, sp in (("fine", FINGER_SPACING), ("coarse", 1.5 * FINGER_SPACING)):
            fp, side = finger_points(sp)
            self.fingers[name] = (torch.as_tensor(fp, dtype=torch.float32),
                                  torch.as_tensor(side, dtype=torch.float32))  # fmt: skip
        self.gripper_pts = {}
        for name, sp in (("fine", GRIPPER_SPACING), ("coarse", 1.5 * GRIPPER_SPACING)):
            gp, gside = finger_points(sp, palm=True)
            self.gripper_pts[name] = (torch.as_tensor(gp, dtype=torch.float32),
                                      torch.as_tensor(gside, dtype=torch.float32))  # fmt: skip
        # the closed fingers are checked where they close: at the pick, and at the place
        # pose `place_clearance` above the target, where motion releases
        self.T_close = {"pick": self.ctx.T_init.clone(), "place": self.ctx.T_target.clone()}
        self.T_close["place"][2, 3] += self.s.motion.place_clearance

    # --- 1. proposals ------------------------------------------------------------------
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
        Tr[:, :3, :3] = _rot_about(np.array([1.0, 0.0, 0.0]), th)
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

    # --- 2. screen -----------------------------------------------------------------------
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

    # --- 3. exact checks per grasp -------------------------------------------------------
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

    # --- 4. pairs and handovers ----------------------------------------------------------
    def role_ctx(self, H: str, R: str):
        ctx = self.ctx
        if (H, R) == (ctx.holding, ctx.receiving):
            return ctx
        return replace(ctx, holding=H, receiving=R, ho_dir=-ctx.ho_dir)

    def pair(self, picks: GraspPool, places: GraspPool, n: int, used: set) -> list:
        """Up to n (i, j) pairs of pick i and place j whose grippers clear each other on the
        object, best confidence first, each grasp in at most a few pairs (diversity)."""
        if not picks.G or not places.G or n <= 0:
            return []
        S = self.ctx.spheres_coarse
        Gp = torch.as_tensor(np.stack(picks.G), dtype=torch.float32)
        Gq = torch.as_tensor(np.stack(places.G), dtype=torch.float32)
        ca, cb = sphere_centres(Gp, S), sphere_centres(Gq, S)  # (A, K, 3), (B, K, 3)
        A, B, K = len(Gp), len(Gq), len(S)
        d = torch.cdist(ca.reshape(A * K, 3), cb.reshape(B * K, 3)).reshape(A, K, B, K)
        d = (d - (S[:, 3][:, None, None] + S[:, 3][None, None, :])).amin(dim=(1, 3))  # (A, B)
        score = np.asarray(picks.conf)[:, None] + np.asarray(places.conf)[None, :]
        # coarse spheres (4.5 cm grid, fingers open 10 cm): an overlap is only a hint (the
        # exact check with the real opening decides); clearer pairs first
        overlap = d.numpy() <= -0.04
        self.overlapping += int(overlap.sum())
        self.paired += A * B
        score = score + np.clip(d.numpy(), -0.08, 0.0) * 10
        # the pairs that clear each other first (best score), the overlapping ones after
        order = np.lexsort(((-score).ravel(), overlap.ravel()))
        cap = max(2, int(math.ceil(2 * n / max(1, min(A, B)))))
        use_a, use_b, out = Counter(), Counter(), []
        wa = np.array([c.width for c in picks.check])
        wb = np.array([c.width for c in places.check])
        Ga, Gb = np.stack(picks.G), np.stack(places.G)
        chunk = max(64, 2 * n)
        for start in range(0, len(order), chunk):
            cand = [divmod(int(f), B) for f in order[start : start + chunk]]
            cand = [(i, j) for i, j in cand if np.isfinite(score[i, j])]
            if not cand:
                break
            ii, jj = np.array(cand).T
            # both grippers closed on the object at the regrasp: boxes that intersect
            # (within the checker's 3 mm robot clearance) fail at any handover pose
            hit = grippers_overlap(Ga[ii], wa[ii], Gb[jj], wb[jj], margin=GRIPPER_GAP)
            self.grippers_hit += int(hit.sum())
            for (i, j), h in zip(cand, hit, strict=True):
                if h or (id(picks), i, j) in used or use_a[i] >= cap or use_b[j] >= cap:
                    continue
                out.append((i, j))
                used.add((id(picks), i, j))
                use_a[i] += 1
                use_b[j] += 1
                if len(out) == n:
                    return out
        return out

    def handovers(self, H, R, Gp: np.ndarray, Gq: np.ndarray, m: int, gen) -> np.ndarray:
        """Handover poses (n, m, 4, 4) of the holding gripper for pairs of object-frame
        grasps Gp, Gq (n, 4, 4): the object turned so the holding approach points along d
        and the receiving one against it, at m angles about d, the holding TCP in the
        region."""
        ctx = self.role_ctx(H, R)
        d = ctx.ho_dir.double().numpy()
        n = len(Gp)
        v = Gp[:, :3, 2] - Gq[:, :3, 2]
        nv = np.linalg.norm(v, axis=1, keepdims=True)
        v = np.where(nv > 1e-6, v / np.maximum(nv, 1e-12), Gp[:, :3, 2])
        R0 = _rot_to(v, np.repeat(d[None], n, 0))  # (n, 3, 3)
        th = (np.arange(m)[None] + gen.random((n, m))) * (2 * np.pi / m)
        Rd = _rot_about(d, th.reshape(-1)).reshape(n, m, 3, 3)
        Ro = Rd @ R0[:, None]
        tcp_obj = Gp[:, :3, 3] + self.ctx.tcp_z * Gp[:, :3, 2]  # holding TCP, object frame
        c = ctx.ho_center.double().numpy()
        half = ctx.ho_half.double().numpy()
        target = c + (gen.random((n, m, 3)) * 2 - 1) * 0.5 * half
        To = np.zeros((n, m, 4, 4))
        To[..., :3, :3] = Ro
        To[..., :3, 3] = target - np.einsum("nmij,nj->nmi", Ro, tcp_obj)
        To[..., 3, 3] = 1.0
        return To @ Gp[:, None]

    # --- 5. the whole mode ---------------------------------------------------------------
    def run(self, cfg: SamplerConfig, log=None):
        from planner.selection.select import Selection

        s, ctx, sc = self.s, self.ctx, cfg.scene
        # at most `proposals` per use, and 2 N when N tuples are asked for fewer
        sc = replace(sc, proposals=min(sc.proposals, max(64, 2 * cfg.pairs)))
        t_start, cpu_start = self.clock(), self.budget_clock()
        timing = Counter()
        counts: Counter = Counter()
        roles = [self.cell_roles]
        if sc.roles != "cell":
            roles.append(self.cell_roles[::-1])
        arms_for = {"pick": sorted({r[0] for r in roles}), "place": sorted({r[1] for r in roles})}
        pools = {(u, a): GraspPool() for u in USES for a in arms_for[u]}
        rng = np.random.default_rng(cfg.seed)
        used: set = set()
        self.overlapping = self.paired = self.grippers_hit = 0
        tuples: list[dict] = []  # every tuple checked exactly
        lost = {k: 0 for k in STAGES}
        lost.update(ho_screen=0)
        P_obj = ctx.perception.P_object
        batches, smc = 0, Counter()

        def screened_out(u):  # proposals the screen rejected before any IK
            return sum(counts[f"{u}_{k}"] for k in ("sdf", "fingers", "gripper"))

        for b in range(sc.max_batches):
            cf = sum(t["ok"] for t in tuples)
            spent, wall = self.budget_clock() - cpu_start, self.clock() - t_start
            if b > 0 and (
                cf >= sc.cf_target
                or (cf > 0 and b >= sc.feasible_batches)
                or (cf > 0 and sc.time_budget_s is not None and spent > sc.time_budget_s)
                or wall > sc.max_time_s
            ):
                break
            batches += 1
            # a use with no exact-feasible grasp yet gets more of its grasps checked, and
            # more proposals
            starved = {u: b > 0 and not any(pools[(u, a)].G for a in arms_for[u]) for u in USES}
            boost = {u: sc.starved_boost if starved[u] else 1 for u in USES}
            sizes = [sc.proposals * (sc.starved_proposals if starved[u] else 1) for u in USES]
            t0 = self.clock()
            x, st = self.propose(sc, cfg.seed * 7919 + b, sizes)
            smc.update(st)
            G = s.prior.to_pose(x, s.sampler.feats).detach()
            G64 = _np64(G)
            rows = {"pick": np.arange(sizes[0]), "place": sizes[0] + np.arange(sizes[1])}
            if sc.geometric and any(starved.values()):
                G64, rows = self.add_geometric(G64, rows, starved, sc.geometric,
                                               cfg.seed * 7919 + b, counts)  # fmt: skip
            geo = np.arange(len(G64)) >= len(x)  # the geometric candidates' rows
            for u in USES:
                G64[rows[u]], n_c = self.centre(G64[rows[u]])
                if starved[u]:  # turned only where nothing was feasible: measured on 35
                    # suite tasks, turning every proposal changed the tuples of easy tasks
                    # for ones that executed worse (4 of 35 lost)
                    G64[rows[u]], n_roll = self.roll(G64[rows[u]], u, sc)
                    counts[f"{u}_rolled"] += n_roll
                G64[rows[u]], n_up = self.raise_fingers(G64[rows[u]], u)
                counts[f"{u}_centred"] += n_c
                counts[f"{u}_raised"] += n_up
            G = torch.as_tensor(G64, dtype=G.dtype)
            t1 = self.clock()
            timing["propose_s"] += t1 - t0
            passed = {}
            for u in USES:
                counts[f"{u}_proposed"] += len(rows[u])
                passed[u] = self.screen(u, self.T_obj[u] @ G64[rows[u]], arms_for[u], sc, counts)
            t2 = self.clock()
            timing["screen_s"] += t2 - t1
            # grasp quality of the screened candidates only: discriminator (one call), then
            # the labels' fatal reasons and pad tilt on the most confident ones
            # (at most 4 keep per use, the clearest first)
            cand = {}
            for u in USES:
                c = np.unique(np.concatenate([i for i in passed[u].values()]))
                c = c[np.argsort(-self.clearance[u][c], kind="stable")]
                c = self.unblocked(u, G64[rows[u]], c, 4 * sc.keep * boost[u], counts)
                cand[u] = rows[u][c]
            allc = np.concatenate([cand[u] for u in USES])
            conf = np.zeros(len(G64))
            if len(allc):
                conf[allc] = s.disc.score(P_obj, G[allc].numpy().astype(np.float32), seed=cfg.seed)
            good = np.zeros(len(G64), bool)
            for u in USES:
                # the prior's proposals: the discriminator's floor, the most confident first;
                # the geometric candidates: the clearest first, and every label must pass
                # (the discriminator, trained on the prior's grasps, scores them low)
                cu, n_top = cand[u], 2 * sc.keep * boost[u]
                c = cu[~geo[cu] & (conf[cu] >= cfg.min_confidence)]
                n_low = int((~geo[cu]).sum()) - len(c)
                counts[f"{u}_grasp"] += n_low
                counts[f"{u}_grasp_confidence"] += n_low
                c = c[np.argsort(-conf[c], kind="stable")][:n_top]
                c = np.concatenate([c, cu[geo[cu]][:n_top]])
                if len(c):
                    lab = s.labeler.label(G64[c])
                    tilt = np.degrees(np.arccos(np.clip(lab.cos_cone, -1.0, 1.0)))
                    bad = np.where(geo[c], lab.reason != 0, np.isin(lab.reason, self.fatal))
                    g = ~bad & (tilt <= cfg.max_pad_tilt_deg)
                    counts[f"{u}_grasp"] += int((~g).sum())
                    counts[f"{u}_grasp_tilt"] += int((~bad & (tilt > cfg.max_pad_tilt_deg)).sum())
                    for r in np.unique(lab.reason[bad]):
                        counts[f"{u}_grasp_{REASONS[r]}"] += int(((lab.reason == r) & bad).sum())
                    good[c[g]] = True
            t3 = self.clock()
            timing["quality_s"] += t3 - t2
            # every pick / place pair so far had overlapping grippers: the grasps that clear
            # one of the other use's (its feasible ones and this batch's good candidates)
            # are checked first (both fixed in the object frame)
            crowded = cf == 0 and self.paired > 0 and self.grippers_hit >= self.paired
            partners = {u: None for u in USES}
            if crowded:
                stroke = self.s.filter.stroke
                for u, o in zip(USES, USES[::-1], strict=True):
                    Gs = [g for a in arms_for[o] for g in pools[(o, a)].G]
                    ws = [c.width for a in arms_for[o] for c in pools[(o, a)].check]
                    new = rows[o][good[rows[o]]]
                    if len(new):
                        span, _ = self._span(torch.as_tensor(G64[new], dtype=torch.float32))
                        Gs += list(G64[new])
                        ws += np.minimum(2 * span.numpy(), stroke).tolist()
                    if Gs:
                        partners[u] = (np.stack(Gs[::-1]), np.array(ws[::-1]))
            for u in USES:
                T = self.T_obj[u] @ G64[rows[u]]
                for arm, idx in passed[u].items():
                    idx = idx[good[rows[u][idx]]]
                    self.check_grasps(u, arm, T, idx, conf[rows[u]], G64[rows[u]],
                                      pools[(u, arm)], sc, counts, boost[u],
                                      partners[u], sc.direct_place and starved[u])  # fmt: skip
            t3b = self.clock()
            timing["check_s"] += t3b - t3
            t3 = t3b
            self._tuples(cfg, roles, pools, used, tuples, lost, rng, counts)
            timing["tuples_s"] += self.clock() - t3
            # nothing reachable for any arm: more batches cannot help
            if any(
                all(
                    counts[f"{u}_{a}_ik"] >= counts[f"{u}_proposed"] - screened_out(u)
                    for a in arms_for[u]
                )
                and counts[f"{u}_proposed"] > screened_out(u)
                for u in USES
            ):
                break
        t_rank = self.clock()
        sel = Selection(
            task=ctx.scene.task.name,
            mode=cfg.mode,
            seed=cfg.seed,
            settings={
                "pairs": cfg.pairs,
                "max_pad_tilt_deg": cfg.max_pad_tilt_deg,
                "scene": {k: getattr(sc, k) for k in sc.__dataclass_fields__ if k != "resample"}
                | {"resample": None if sc.resample is None else vars(sc.resample)},
            },
            feasible=False,
            cf=int(sum(t["ok"] for t in tuples)),
            n=len(tuples),
            lost=lost,
        )
        counts["pairs"], counts["pairs_overlap"] = self.paired, self.overlapping
        counts["pairs_grippers_hit"] = self.grippers_hit
        sel.screen = dict(counts) | {"batches": batches, **{f"smc_{k}": v for k, v in smc.items()}}
        terms = self._terms(tuples, cfg.params)
        if terms:
            sel.mean_terms = {k: float(np.mean(v)) for k, v in terms.items()}
        feas = [t for t in tuples if t["ok"]]
        if feas:
            self._rank(sel, feas, sc)
            sel.feasible = True
            if log is not None:
                self._log_final(log, feas)
        else:
            sel.reason = "no feasible tuple: " + self.reason(sel, counts, arms_for)
        t_end = self.clock()
        timing["rank_s"] = t_end - t_rank
        sel.timings = {"context_s": s.context_s, "sample_s": timing["propose_s"],
                       "filter_s": timing["screen_s"] + timing["check_s"] + timing["tuples_s"],
                       "rank_s": timing["rank_s"] + timing["quality_s"],
                       "total_s": t_end - t_start}  # fmt: skip
        sel.timings |= {k: float(v) for k, v in timing.items()}
        return sel

    def _tuples(self, cfg, roles, pools, used, tuples, lost, rng, counts):
        """Pairs for each role, handover candidates, exact tuple checks (appends tuples)."""
        f, sc = self.s.filter, cfg.scene
        avail = {r: min(len(pools[("pick", r[0])].G) * len(pools[("place", r[1])].G), cfg.pairs)
                 for r in roles}  # fmt: skip
        total = sum(avail.values())
        if total == 0:
            return
        for H, R in roles:
            n_r = int(round(cfg.pairs * avail[(H, R)] / total))
            picks, places = pools[("pick", H)], pools[("place", R)]
            pairs = self.pair(picks, places, n_r, used)
            if not pairs:
                continue
            Gp = np.stack([picks.G[i] for i, _ in pairs])
            Gq = np.stack([places.G[j] for _, j in pairs])
            m = sc.handovers
            HO = self.handovers(H, R, Gp, Gq, m, rng)  # (n, m, 4, 4)
            RG = HO @ np.linalg.inv(Gp)[:, None] @ Gq[:, None]
            n = len(pairs)
            hoF, rgF = HO.reshape(-1, 4, 4), RG.reshape(-1, 4, 4)
            pp = pre_poses({"pk": hoF, "ho": hoF, "rg": rgF, "pl": rgF}, self.s.motion)
            s_ho, s_rg = f._ik(H, hoF), f._ik(R, rgF)
            s_pre, s_ret = f._ik(R, pp["prerg"]), f._ik(H, pp["ho_retreat"])
            s_mid = f._ik(R, pp["prerg_mid"])
            clear = (self.sdf_clearance(hoF) > sc.screen_clearance) & (
                self.sdf_clearance(rgF) > sc.screen_clearance
            )
            okc = s_ho.ok.any(1) & s_rg.ok.any(1) & s_pre.ok.any(1) & clear
            # joint travel proxy per candidate: PK branch -> nearest HO branch, nearest RG
            # branch -> PL branch
            q_pk = np.stack([picks.check[i].branches[0] for i, _ in pairs])
            q_pl = np.stack([places.check[j].branches[0] for _, j in pairs])
            dho = np.abs(s_ho.q - np.repeat(q_pk, m, 0)[:, None]).sum(-1)
            drg = np.abs(s_rg.q - np.repeat(q_pl, m, 0)[:, None]).sum(-1)
            cost = np.where(s_ho.ok, dho, np.inf).min(1) + np.where(s_rg.ok, drg, np.inf).min(1)
            cost = np.where(okc, cost, np.inf).reshape(n, m)
            for p, (i, j) in enumerate(pairs):
                cands = [c for c in np.argsort(cost[p]) if np.isfinite(cost[p, c])][:2]
                rec = {"roles": (H, R), "ok": False, "pick": picks.check[i],
                       "place": places.check[j], "G_pk": Gp[p], "G_pl": Gq[p],
                       "pk": picks.T[i], "pl": places.T[j],
                       "conf": (picks.conf[i], places.conf[j])}  # fmt: skip
                if not cands:
                    lost["ho_screen"] += 1
                    rec.update(ho=HO[p, 0], rg=RG[p, 0])
                    tuples.append(rec)
                    continue
                why = None
                for c in cands:
                    r = p * m + c
                    pick = picks.check[i]
                    q, why = f.tuple_check(H, R, pick, places.check[j], pick.G, s_ho, r,
                                           s_rg, s_pre, s_ret, fast=True,
                                           mid_sol=s_mid)  # fmt: skip
                    rec.update(ho=HO[p, c], rg=RG[p, c])
                    if q is not None:
                        rec.update(ok=True, q=q)
                        break
                if not rec["ok"]:
                    lost[why] += 1
                tuples.append(rec)

    def _terms(self, tuples, params) -> dict:
        """The method's energy terms of the checked tuples (per role context), numpy."""
        out: dict[str, list] = {}
        for roles in {t["roles"] for t in tuples}:
            ts = [t for t in tuples if t["roles"] == roles]
            ctx = self.role_ctx(*roles)
            f32 = {k: torch.as_tensor(np.stack([t[k] for t in ts]), dtype=torch.float32)
                   for k in ("G_pk", "G_pl", "pk", "ho", "rg", "pl")}  # fmt: skip
            b = KeyPoseBatch(*(f32[k] for k in ("G_pk", "G_pl", "pk", "ho", "rg", "pl")))
            with torch.no_grad():
                terms = all_terms(ctx, b, params, self.s.ik)
            for t, k in zip(ts, range(len(ts)), strict=True):
                t["terms"] = {n: float(v[k]) for n, v in terms.items()}
            for n, v in terms.items():
                out.setdefault(n, []).extend(v.numpy().tolist())
        return out

    def _rank(self, sel, feas, sc: SceneConfig) -> None:
        from planner.selection.select import _norm

        travel = np.array([l1(t["q"]["pk"], t["q"]["ho"]) + l1(t["q"]["rg"], t["q"]["pl"])
                           for t in feas])  # fmt: skip
        conf = np.array([(t["conf"][0] + t["conf"][1]) / 2 for t in feas])
        comp = sc.w_conf * _norm(conf) + (1 - sc.w_conf) * (1 - _norm(travel))
        if sc.roles == "prefer":
            comp = comp + sc.role_bonus * np.array([t["roles"] == self.cell_roles for t in feas])
        # direct places after the others: the motion plans into the place and out of it
        # without the straight approach and retreat
        comp = comp - 2.0 * np.array([t["place"].direct for t in feas])
        order = np.argsort(-comp, kind="stable")

        def poses(t):
            return {k: np.asarray(t[k], float).tolist() for k in ("pk", "ho", "rg", "pl")}

        def configs(t):
            H, R = t["roles"]
            arm_of = {"pk": H, "ho": H, "prerg": R, "rg": R, "pl": R}
            return {k: {arm_of[k]: np.asarray(q).tolist()} for k, q in t["q"].items()}

        best = feas[order[0]]
        sel.key_poses = poses(best)
        sel.q = configs(best)
        sel.roles = list(best["roles"])
        sel.alternatives = [poses(feas[k]) for k in order[1:10]]
        sel.alternatives_q = [configs(feas[k]) for k in order[1:10]]
        sel.alternatives_roles = [list(feas[k]["roles"]) for k in order[1:10]]
        sel.confidence = {"pk": float(best["conf"][0]), "pl": float(best["conf"][1])}
        sel.energies = dict(best.get("terms", {})) | {"travel": float(travel[order[0]])}
        sel.composite = float(comp[order[0]])

    def _log_final(self, log, feas) -> None:
        f32 = {k: torch.as_tensor(np.stack([t[k] for t in feas]), dtype=torch.float32)
               for k in ("pk", "ho", "rg", "pl")}  # fmt: skip
        b = KeyPoseBatch(None, None, f32["pk"], f32["ho"], f32["rg"], f32["pl"])
        log(1, 0, 0, b, None)

    # --- failure reasons -----------------------------------------------------------------
    def _blockers(self, stage_prefix: str) -> list[str]:
        """What collided most in the exact checks of these stages (at most 3 names)."""
        cnt = Counter()
        for st, c in self.s.filter.blockers.items():
            if st.startswith(stage_prefix):
                cnt.update(c)
        names = Counter()
        for k, v in cnt.items():
            kind, _, geom = k.partition(": ")
            if kind == "robot-robot":
                names["the other arm"] += v
            elif kind == "robot-object":  # the gripper into the object it is to grasp
                names["the object itself"] += v
            elif not geom.startswith(("left/", "right/")):
                names[geom] += v
        return [n for n, _ in names.most_common(3)]

    def reason(self, sel, counts: Counter, arms_for: dict) -> str:
        """One line that says which pose fails, why, and what to change."""
        task = self.ctx.scene.task
        for u, what, T_obj, pre in (
            ("pick", "object", task.T_world_object_init, "pk"),
            ("place", "target", task.T_world_object_target, "pl"),
        ):
            arms = arms_for[u]
            n = counts[f"{u}_proposed"]
            ok = sum(counts[f"{u}_{a}_ok"] for a in arms)
            if ok:
                continue
            p = T_obj[:3, 3]
            dist = min(float(np.linalg.norm(p - self.base_pos[a])) for a in arms)
            grasp = counts[f"{u}_grasp"]
            sdf = sum(counts[f"{u}_{k}"] for k in ("sdf", "fingers", "gripper"))
            rest = n - sdf
            ik = min(counts[f"{u}_{a}_ik"] + counts[f"{u}_{a}_{pre}_ik"] for a in arms)
            who = "either arm" if len(arms) > 1 else f"the {arms[0]} arm"
            if rest > 0 and ik >= rest:
                return (
                    f"the {what} at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m is out of reach of "
                    f"{who}: {ik} of {rest} collision-free {u} grasps have no IK solution "
                    f"({dist:.2f} m from the nearest arm base); move it closer to an arm"
                )
            exact = min(
                counts[f"{u}_{a}_{pre}_collision"] + counts[f"{u}_{a}_{pre}_pre"] for a in arms
            )
            if grasp and (grasp >= rest - ik or exact == 0):
                why = sorted(((counts[f"{u}_grasp_{k}"], v) for k, v in GRASP_FAULTS.items()
                              if counts[f"{u}_grasp_{k}"]), reverse=True)  # fmt: skip
                why = ", ".join(f"{c} {v}" for c, v in why[:4]) or "poor grasps"
                return (
                    f"no {u} grasp is good enough: of the {grasp} most clear of the scene "
                    f"(of {n} proposed), {why}; check the object's size and what is around "
                    f"the {what}"
                )
            hit = self._blockers(pre)
            blockers = ", ".join(hit) or "the table or fixtures"
            around = ", ".join(b for b in hit if b != "the object itself") if hit else blockers
            link = min(counts[f"{u}_{a}_link"] for a in arms)
            return (
                f"the {u} is blocked on every side by {blockers}: of {n} {u} grasps "
                f"proposed, {sdf} collide with the scene and {link} with the arm in the "
                f"screen, {ik} are out of reach, {grasp} are poor grasps, and all {exact} "
                f"checked exactly collide (gripper, arm or approach); "
                + (
                    f"move the {what} away from {around} or give the gripper room"
                    if around
                    else "check the object's size and shape against the gripper's"
                )
            )
        stages = {k: v for k, v in sel.lost.items() if v}
        worst = max(stages, key=stages.get) if stages else "none"
        n_hit = max(counts["pairs_overlap"], counts["pairs_grippers_hit"])
        crowded = counts["pairs"] and n_hit >= 0.9 * counts["pairs"]
        if worst in ("rg_collision", "none") and crowded:
            return (
                f"the grippers overlap on the object in {n_hit} of "
                f"{counts['pairs']} pick/place pairs and collide at the regrasp in "
                f"{sel.lost['rg_collision']} of {sel.n} tuples: it is too small for two "
                "grippers at once (a larger object, or a target pose that leaves room for "
                "other grasps)"
            )
        hint = {
            "ho_screen": "no handover pose is reachable for both arms: widen the cell's "
            "handover region or move it between the arms",
            "ho_collision": "the holding arm collides at the handover "
            f"({', '.join(self._blockers('ho')) or 'the scene'}): move the handover region",
            "rg_collision": "the grippers (or arms) collide at the regrasp: the object is "
            "too small for two grippers, or the handover region too tight",
            "ho_ik": "the handover is out of reach of the holding arm: move the region",
            "rg_ik": "the regrasp is out of reach of the receiving arm: move the region",
            "ho_pre": "the holding arm cannot back off after the handover",
        }.get(worst, "")
        return (
            f"none among {sel.n} tuples: picks and places are feasible but "
            + ", ".join(f"{k} {v}" for k, v in stages.items())
            + f" (most at {worst}{': ' + hint if hint else ''})"
        )
