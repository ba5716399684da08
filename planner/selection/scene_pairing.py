"""Pairs and handovers of the scene-aware selection: exact-feasible picks and places paired
for each role assignment where the grippers clear each other on the object, handover
candidates for each pair (the object turned so the holding gripper approaches along the
handover direction and the receiving one against it), screened, and the best checked
exactly (TupleFilter.tuple_check).

A mixin of planner.selection.scene.SceneSelection (its state is set up there)."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace

import numpy as np
import torch

from planner.handoff import Roles, pre_poses
from planner.selection.energies import sphere_centres
from planner.selection.geomsdf import grippers_overlap
from planner.selection.scene_base import GRIPPER_GAP, Candidate, GraspPool
from twin.poses import rot_about, rot_between


class Pairing:
    """Step 4 of the scene mode: pairs, handovers, the exact tuple checks."""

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
        R0 = rot_between(v, np.repeat(d[None], n, 0))  # (n, 3, 3)
        th = (np.arange(m)[None] + gen.random((n, m))) * (2 * np.pi / m)
        Rd = rot_about(d, th.reshape(-1)).reshape(n, m, 3, 3)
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

    def _tuples(self, cfg, roles, pools, used, tuples, lost, rng, counts):
        """Pairs for each role assignment, handover candidates, exact tuple checks (appends a
        Candidate per pair to `tuples`)."""
        f, sc = self.s.filter, cfg.scene
        avail = {r: min(len(pools[("pick", r.holding)].G) * len(pools[("place", r.receiving)].G),
                        cfg.pairs)
                 for r in roles}  # fmt: skip
        total = sum(avail.values())
        if total == 0:
            return
        for H, R in roles:
            n_r = int(round(cfg.pairs * avail[Roles(H, R)] / total))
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
                rec = Candidate(
                    Roles(H, R), picks.check[i], places.check[j], Gp[p], Gq[p], picks.T[i],
                    places.T[j], (picks.conf[i], places.conf[j]),
                )  # fmt: skip
                if not cands:
                    lost["ho_screen"] += 1
                    rec.ho, rec.rg = HO[p, 0], RG[p, 0]
                    tuples.append(rec)
                    continue
                why = None
                for c in cands:
                    r = p * m + c
                    pick = picks.check[i]
                    q, why = f.tuple_check(H, R, pick, places.check[j], pick.G, s_ho, r,
                                           s_rg, s_pre, s_ret, fast=True,
                                           mid_sol=s_mid)  # fmt: skip
                    rec.ho, rec.rg = HO[p, c], RG[p, c]
                    if q is not None:
                        rec.ok, rec.q = True, q
                        break
                if not rec.ok:
                    lost[why] += 1
                tuples.append(rec)
