"""Exact feasibility filter of candidate tuples: analytic IK + MuJoCo collision of the cell.

A tuple survives when every key pose has an IK branch whose whole-cell state is collision
free: PK (object resting at its initial pose), PL (object resting at its target), HO (the
holding gripper carries the object, the other arm at home) and RG (the receiving gripper
at the object held at HO). Grippers are opened to the grasp's width plus a clearance, the
holding gripper is closed on the object. The RG stage also requires the pre-regrasp pose
(RG backed off along its approach, where the receiving arm waits during the handover) to be
reachable and free with the holding arm at HO: the motion generator starts the regrasp there.
Losses are counted per filter stage.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.kinematics import AnalyticIK
from planner.motion.collision import CellChecker, Held
from planner.motion.keyconfig import wrapped_l1
from planner.motion.sequence import MotionConfig, held_width
from twin.gripper import gripper_geometry
from twin.scene import Scene

STAGES = ("pk_ik", "pk_collision", "pl_ik", "pl_collision", "ho_ik", "ho_collision",
          "rg_ik", "rg_collision")  # fmt: skip


@dataclass
class FilterResult:
    feasible: np.ndarray  #: (N,) bool
    q: dict = field(default_factory=dict)  #: i -> {"pk","ho","rg","pl": (6,)} for survivors
    lost: dict = field(default_factory=dict)  #: stage -> count of tuples lost there

    @property
    def cf(self) -> int:
        return int(self.feasible.sum())


class TupleFilter:
    def __init__(self, scene: Scene, P_object: np.ndarray, clearance: float = 0.03):
        self.scene, self.P = scene, P_object
        self.checker = CellChecker(scene)
        self.ik = AnalyticIK(scene.cell.T_flange_grasp)
        self.H, self.R = scene.cell.holding_arm, scene.cell.receiving_arm
        self.home = {a: scene.cell.home(a) for a in (self.H, self.R)}
        self.stroke = gripper_geometry().stroke
        self.clearance = clearance

    def _ik(self, arm: str, T: np.ndarray):
        Tb = np.linalg.inv(self.scene.cell.T_world_base(arm)) @ T
        ref = np.repeat(self.home[arm][None], len(T), 0)
        return self.ik.solve(Tb, ref)

    def _free_branches(self, arm, q8, ok8, state, ctx):
        return list(q8[self.checker.free_branches(arm, q8, ok8, state, **ctx)])

    def run(self, pk, ho, rg, pl) -> FilterResult:
        """pk, ho, rg, pl: (N, 4, 4) world key poses (numpy)."""
        N = len(pk)
        H, R, home = self.H, self.R, self.home
        T0 = self.scene.task.T_world_object_init
        T1 = self.scene.task.T_world_object_target
        sol = {k: self._ik(a, T) for k, a, T in (("pk", H, pk), ("ho", H, ho), ("rg", R, rg),
                                                  ("pl", R, pl))}  # fmt: skip
        prerg = rg.copy()
        prerg[:, :3, 3] -= MotionConfig.pregrasp_offset * rg[:, :3, 2]
        sol["prerg"] = self._ik(R, prerg)
        res = FilterResult(feasible=np.zeros(N, bool), lost={s: 0 for s in STAGES})
        for i in range(N):
            G_pk = np.linalg.inv(pk[i]) @ T0
            G_pl = np.linalg.inv(pl[i]) @ T1
            w_pk, w_pl = held_width(G_pk, self.P), held_width(G_pl, self.P)
            pre = {H: min(self.stroke, w_pk + self.clearance),
                   R: min(self.stroke, w_pl + self.clearance)}  # fmt: skip
            open_both = {H: self.stroke, R: self.stroke}
            stages = [
                ("pk", H, {R: home[R]}, {"width": open_both | {H: pre[H]}, "T_world_object": T0}),
                ("pl", R, {H: home[H]}, {"width": open_both | {R: pre[R]}, "T_world_object": T1}),
            ]
            found, ok = {}, True
            for key, arm, other, ctx in stages:
                if not sol[key].ok[i].any():
                    res.lost[f"{key}_ik"] += 1
                    ok = False
                    break
                br = self._free_branches(arm, sol[key].q[i], sol[key].ok[i], other, ctx)
                if not br:
                    res.lost[f"{key}_collision"] += 1
                    ok = False
                    break
                found[key] = br
            if not ok:
                continue
            held = Held(H, G_pk)
            ctx_ho = {"width": {H: w_pk, R: self.stroke}, "held": held}
            if not sol["ho"].ok[i].any():
                res.lost["ho_ik"] += 1
                continue
            br_ho = self._free_branches(H, sol["ho"].q[i], sol["ho"].ok[i], {R: home[R]}, ctx_ho)
            if not br_ho:
                res.lost["ho_collision"] += 1
                continue
            if not sol["rg"].ok[i].any():
                res.lost["rg_ik"] += 1
                continue
            # RG with the holding arm at its HO configuration nearest to the pick
            br_ho.sort(key=lambda q: wrapped_l1(q, found["pk"][0]))
            ctx_rg = {"width": {H: w_pk, R: pre[R]}, "held": held}
            best = None
            for q_ho in br_ho[:2]:
                br_rg = self._free_branches(R, sol["rg"].q[i], sol["rg"].ok[i], {H: q_ho}, ctx_rg)
                if (
                    br_rg
                    and self.checker.free_branches(
                        R, sol["prerg"].q[i], sol["prerg"].ok[i], {H: q_ho}, **ctx_rg
                    ).any()
                ):
                    best = (q_ho, br_rg)
                    break
            if best is None:
                res.lost["rg_collision"] += 1
                continue
            q_ho, br_rg = best
            q_pk = min(found["pk"], key=lambda q: wrapped_l1(q, q_ho))
            q_rg, q_pl = min(
                ((a, b) for a in br_rg for b in found["pl"]),
                key=lambda ab: wrapped_l1(ab[0], ab[1]),
            )
            res.feasible[i] = True
            res.q[i] = {"pk": q_pk, "ho": q_ho, "rg": q_rg, "pl": q_pl}
        return res
