"""The adapted ReorientBot baseline of the paper: sample, combine everything, filter, score.

100 pick and 100 place grasps from the prior, drawn as GraspGen is used: plain reverse
diffusion (noise scale 1, as the guided sampler), kept when the discriminator's confidence
reaches 0.5 (the most confident others fill up when too few do); 100 random handover poses;
all 100^3 combinations with g_RG = h(...). Filters: analytic IK for every pose, scene and
self collision of each single pose (dual-arm inter-collisions ignored, as in the paper),
joint ranges; score: total L1 joint displacement PK->HO + RG->PL with the best IK branches.
Vectorised over the combinations; the exact RG collision check runs lazily on the
best-scored combinations only (there are a million).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from planner.grasp import Discriminator
from planner.handoff import KeyPoses, held_width
from planner.kinematics import AnalyticIK
from planner.kinematics.pose import orthonormal
from planner.motion.collision import CellChecker
from planner.motion.keyconfig import wrapped_l1
from planner.selection.context import SelectionContext
from planner.selection.sampler import sample_handover
from planner.selection.tuple import pose_from_vec
from twin.gripper import gripper_geometry

MIN_CONFIDENCE = 0.5  #: grasps of the prior kept for the combinations (GraspGen-style)
RG_CLEARANCE = 0.03  #: [m] regrasp opening beyond the held width in the RG check


@dataclass
class BaselineResult:
    key_poses: KeyPoses | None
    score: float  #: L1 joint displacement of the chosen combination [rad]
    combinations: int
    ik_feasible: int  #: combinations surviving the IK and single-pose collision filters
    cf: int  #: collision-free among the `checked` best-scored combinations
    checked: int
    time_s: float


def _wl1_pairs(qa: np.ndarray, qb: np.ndarray, oka, okb) -> np.ndarray:
    """min over branch pairs of the wrapped L1: qa (A, 8, 6), qb (B, 8, 6) -> (A, B)."""
    c = wrapped_l1(qa[:, None, :, None, :], qb[None, :, None, :, :])  # (A, B, 8, 8)
    mask = oka[:, None, :, None] & okb[None, :, None, :]
    return np.where(mask, c, np.inf).min(axis=(2, 3))


class ReorientBotBaseline:
    def __init__(
        self, ctx: SelectionContext, prior, n: int = 100, check_top: int = 1000, disc=None
    ):
        self.ctx, self.prior, self.n, self.check_top = ctx, prior, n, check_top
        self.disc = disc if disc is not None else Discriminator.load()
        self.scene = ctx.scene
        self.ik = AnalyticIK(self.scene.cell.T_flange_grasp)
        self.checker = CellChecker(self.scene)
        self.H, self.R = ctx.holding, ctx.receiving
        self.home = {a: self.scene.cell.home(a) for a in (self.H, self.R)}

    def _solve(self, arm, T):
        Tb = np.linalg.inv(self.scene.cell.T_world_base(arm)) @ T
        return self.ik.solve(Tb, np.repeat(self.home[arm][None], len(T), 0))

    def _single_pose_free(self, arm, sol, ctx) -> np.ndarray:
        """(P, 8) ok mask with colliding branches removed (scene + self only)."""
        other = self.R if arm == self.H else self.H
        state = {other: self.home[other]}
        return np.stack(
            [self.checker.free_branches(arm, q, ok, state, **ctx) for q, ok in zip(sol.q, sol.ok)]
        )

    def run(self, seed: int = 0) -> BaselineResult:
        t0 = time.perf_counter()
        n, ctx = self.n, self.ctx
        P = ctx.perception.P_object
        G = self.prior.sample(P, 4 * n, seed, noise_scale=1.0, refine_steps=0)
        conf = self.disc.score(P, G, seed)
        good = np.flatnonzero(conf >= MIN_CONFIDENCE)[: 2 * n]  # sample order: random
        rest = np.setdiff1d(np.argsort(-conf, kind="stable"), good, assume_unique=True)
        G = G[np.concatenate([good, rest[: 2 * n - len(good)]])]
        gen = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            ho = orthonormal(pose_from_vec(sample_handover(ctx, n, gen)).numpy())
        T0 = self.scene.task.T_world_object_init
        T1 = self.scene.task.T_world_object_target
        pk = orthonormal(T0 @ G[:n])
        pl = orthonormal(T1 @ G[n:])
        stroke = gripper_geometry().stroke
        s_pk, s_pl, s_ho = self._solve(self.H, pk), self._solve(self.R, pl), self._solve(self.H, ho)
        P = ctx.perception.P_object
        wide = {self.H: stroke, self.R: stroke}
        ok_pk = self._single_pose_free(self.H, s_pk, {"width": wide, "T_world_object": T0})
        ok_pl = self._single_pose_free(self.R, s_pl, {"width": wide, "T_world_object": T1})
        ok_ho = self._single_pose_free(self.H, s_ho, {"width": wide})
        c_pkho = _wl1_pairs(s_pk.q, s_ho.q, ok_pk, ok_ho)  # (n_pk, n_ho)
        best = (np.inf, None)
        G_pk_inv = np.linalg.inv(G[:n])
        total = np.full((n, n, n), np.inf)  # [pick i, handover k, place j]
        for i in range(n):  # one pick grasp at a time: n^2 combinations per chunk
            if not np.isfinite(c_pkho[i]).any():
                continue
            rg = ho[:, None] @ (G_pk_inv[i] @ G[n:])[None]  # rg[k, j] = ho_k G_pk_i^-1 G_pl_j
            s_rg = self._solve(self.R, rg.reshape(-1, 4, 4))
            q_rg = s_rg.q.reshape(n, n, 8, 6)
            ok_rg = s_rg.ok.reshape(n, n, 8)
            c = wrapped_l1(q_rg[:, :, :, None, :], s_pl.q[None, :, None, :, :])  # (k, j, 8, 8)
            mask = ok_rg[:, :, :, None] & ok_pl[None, :, None, :]
            total[i] = c_pkho[i][:, None] + np.where(mask, c, np.inf).min(axis=(2, 3))
        flat = total.ravel()
        feasible = int(np.isfinite(flat).sum())
        order = np.argsort(flat)[: min(self.check_top, feasible)]
        cf, checked = 0, 0
        for idx in order:
            i, k, j = np.unravel_index(idx, total.shape)
            checked += 1
            rg = ho[k] @ G_pk_inv[i] @ G[n + j]
            if self._rg_free(rg, held_width(np.linalg.inv(pl[j]) @ T1, P)):
                cf += 1
                if flat[idx] < best[0]:
                    best = (float(flat[idx]), KeyPoses(pk[i], ho[k], rg, pl[j]))
        return BaselineResult(
            key_poses=best[1],
            score=float(best[0]),
            combinations=n**3,
            ik_feasible=feasible,
            cf=cf,
            checked=checked,
            time_s=time.perf_counter() - t0,
        )

    def _rg_free(self, rg: np.ndarray, width: float) -> bool:
        sol = self._solve(self.R, rg[None])
        g = gripper_geometry()
        ctx = {"width": {self.R: min(g.stroke, width + RG_CLEARANCE)}}
        state = {self.H: self.home[self.H]}
        return bool(self.checker.free_branches(self.R, sol.q[0], sol.ok[0], state, **ctx).any())
