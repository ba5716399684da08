"""Exact feasibility filter of candidate tuples: analytic IK + MuJoCo collision of the cell.

A tuple survives when every key pose has an IK branch whose whole-cell state is collision
free: PK (object resting at its initial pose), PL (object resting at its target), HO (the
holding gripper carries the object, the other arm at home) and RG (the receiving gripper
at the object held at HO). Grippers are opened to the grasp's width plus a clearance, the
holding gripper is closed on the object. The RG stage also requires the pre-regrasp pose
(RG backed off along its approach, where the receiving arm waits during the handover) to be
reachable and free with the holding arm at HO: the motion generator starts the regrasp there;
and halfway along that approach (`prerg_mid`: a gripper that clears the other at both ends
can cross it in between).

Every other pose the motion visits (`pre_poses()` of planner.handoff, from the same
MotionConfig the motion uses) is checked too, on the IK branch nearest its key
configuration (the branch the motion's straight moves stay on): pre-pick and lift (stage
`pk_pre`; the pick also with the fingers closed on the object, where the lift starts),
pre-place, the place pose `place_clearance` up and the place retreat (`pl_pre`),
the holding arm's retreat after the handover (`ho_pre`). At the handover both grippers
closed on the object, then the holding one opened to the first free opening of the
motion's `release_widths` (stage `rg_collision` when none is). A tuple the filter approves can be
planned from the configurations it returns.

The checks come per grasp (`pick_check`, `place_check`: they depend on one grasp and one
arm only, the other arm at home) and per tuple (`tuple_check`), so a selection can check
grasps once and pair them afterwards (planner.selection.scene). Losses are counted per
filter stage; `blockers` names what collided, for the failure reason.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from planner.handoff import MotionConfig, held_width, pre_poses, pregrasp_width, release_widths
from planner.kinematics import AnalyticIK
from planner.motion.collision import CellChecker, Held
from planner.motion.keyconfig import wrapped_l1
from twin.gripper import gripper_geometry
from twin.scene import Scene

#: [rad] a pre-pose's IK branch farther than this (wrapped L1) from its key configuration is
#: another branch: the straight approach between them would pass a singularity
BRANCH_NEAR = 1.5


def l1(a: np.ndarray, b: np.ndarray) -> float:
    """Joint travel [rad] between two configurations (sum over joints of |a - b|)."""
    return float(np.abs(a - b).sum())


STAGES = ("pk_ik", "pk_collision", "pk_pre", "pl_ik", "pl_collision", "pl_pre", "ho_ik",
          "ho_collision", "rg_ik", "rg_collision", "ho_pre")  # fmt: skip


@dataclass
class FilterResult:
    feasible: np.ndarray  #: (N,) bool
    #: i -> {pose: (6,)} for survivors (planner.handoff.CONFIG_POSES): the IK branches checked
    #: here, which motion then plans from (planner.api passes them on)
    q: dict = field(default_factory=dict)
    lost: dict = field(default_factory=dict)  #: stage -> count of tuples lost there
    #: stage -> Counter of what collided ("robot-scene: bin_wall_left", ...)
    blockers: dict = field(default_factory=dict)

    @property
    def cf(self) -> int:
        return int(self.feasible.sum())


@dataclass
class GraspCheck:
    """One grasp checked for one arm (other arm at home): the free key-pose branches whose
    pre-poses are free too (best first), or the stage where it failed."""

    arm: str
    branches: list  #: [(6,)] free branches at the key pose (pick: nearest home first)
    width: float  #: [m] held width of this grasp
    G: np.ndarray  #: (4, 4) T_grasp_object of the grasp
    lost: str | None = None  #: stage name (pk_ik, pk_collision, pk_pre, pl_...) or None
    #: a place passed without a free pre-place and retreat (place_check direct)
    direct: bool = False
    #: per branch (same order): the pre-pose configurations checked with it (pick:
    #: "prepick"; place: "place" and, unless direct, "preplace"), which motion plans from
    pre: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.lost is None

    def pre_for(self, q: np.ndarray) -> dict:
        """The pre-pose configurations checked with branch q (one of `branches`)."""
        for b, p in zip(self.branches, self.pre, strict=False):
            if b is q or np.array_equal(b, q):
                return p
        return {}


class TupleFilter:
    def __init__(
        self,
        scene: Scene,
        P_object: np.ndarray,
        motion: MotionConfig | None = None,
        check_pre_poses: bool = True,
    ):
        """motion: the motion configuration the plan will be made with (pre-pose offsets,
        gripper clearances): the filter checks the poses motion will visit."""
        self.scene, self.P = scene, P_object
        self.motion = motion or MotionConfig()
        self.check_pre_poses = check_pre_poses
        self.checker = CellChecker(scene)
        self.ik = AnalyticIK(scene.cell.T_flange_grasp)
        self.H, self.R = scene.cell.holding_arm, scene.cell.receiving_arm
        self.home = {a: scene.cell.home(a) for a in (self.H, self.R)}
        #: the motion's full opening (open grippers, the caps of every opening it uses)
        self.stroke = self.motion.open_width or gripper_geometry().stroke
        self.clearance = self.motion.pregrasp_clearance
        self.T0 = scene.task.T_world_object_init
        self.T1 = scene.task.T_world_object_target
        self.blockers: dict[str, Counter] = {}

    def _ik(self, arm: str, T: np.ndarray):
        Tb = np.linalg.inv(self.scene.cell.T_world_base(arm)) @ T
        ref = np.repeat(self.home[arm][None], len(T), 0)
        return self.ik.solve(Tb, ref)

    def _free_branches(self, arm, q8, ok8, state, ctx):
        return list(q8[self.checker.free_branches(arm, q8, ok8, state, **ctx)])

    def _blocked(self, stage: str, arm, q, state, ctx) -> None:
        """Record what collides with arm at q (for the failure reason)."""
        c = self.checker.check({**state, arm: q}, **ctx)
        cnt = self.blockers.setdefault(stage, Counter())
        for x in c[:1]:
            robot = ("left/", "right/")
            other = x.geom1 if x.geom2.startswith(robot) else x.geom2
            cnt[f"{x.kind}: {'the other arm' if x.kind == 'robot-robot' else other}"] += 1

    def _likeliest(self, arm, sol, i) -> np.ndarray:
        """The IK branch of pose i nearest the arm's home (the one a blocker is named from: the
        first branch listed is often an elbow-down one that only meets the table)."""
        ok = np.flatnonzero(sol.ok[i])
        return sol.q[i, ok[np.argmin(wrapped_l1(sol.q[i, ok], self.home[arm]))]]

    def _nearest_free(self, arm, sol, i, q_ref, state, ctx) -> np.ndarray | None:
        """The IK branch of a pre-pose nearest q_ref (the one the motion's straight move
        stays on), when it exists and is free; else None."""
        ok = np.flatnonzero(sol.ok[i])
        if not len(ok):
            return None
        q = sol.q[i, ok[np.argmin(wrapped_l1(sol.q[i, ok], q_ref))]]
        if np.abs(wrapped_l1(q, q_ref)) > BRANCH_NEAR:  # another branch: the move would fail
            return None
        return q if self._free(arm, q, state, ctx) else None

    def _free(self, arm, q, state, ctx) -> bool:
        self.checker.set_state({**state, arm: q}, **ctx)
        return not self.checker.collides()

    # --- per grasp ---------------------------------------------------------------------
    def pick_ik(self, arm: str, pk: np.ndarray) -> dict:
        """The IK solutions a pick check needs for poses pk (N, 4, 4) of arm."""
        pp = pre_poses({"pk": pk, "ho": pk, "rg": pk, "pl": pk}, self.motion)
        out = {"pk": self._ik(arm, pk), "prepick": self._ik(arm, pp["prepick"])}
        # the ways motion takes the object off its support, any of which will do: the lift,
        # the extraction back along the approach, the shorter lifts
        out["lift"] = [self._ik(arm, T) for T in (pp["lift"], pp["extract"], *pp["short_lifts"])]
        return out

    def place_ik(self, arm: str, pl: np.ndarray) -> dict:
        pp = pre_poses({"pk": pl, "ho": pl, "rg": pl, "pl": pl}, self.motion)
        return {"pl": self._ik(arm, pl), "preplace": self._ik(arm, pp["preplace"]),
                "place": self._ik(arm, pp["place"]),
                "pl_retreat": self._ik(arm, pp["pl_retreat"])}  # fmt: skip

    def pick_check(self, arm: str, other: str, i: int, sol: dict, T_pk: np.ndarray,
                   T_object: np.ndarray | None = None) -> GraspCheck:  # fmt: skip
        """Pick of grasp i (world pose T_pk) by arm, the other arm at home, the object resting
        at T_object (default: the task's initial pose)."""
        home = self.home
        T0 = self.T0 if T_object is None else T_object
        G = np.linalg.inv(T_pk) @ T0
        w = held_width(G, self.P)
        pre = pregrasp_width(w, self.motion, self.stroke)
        state = {other: home[other]}
        ctx = {"width": {arm: pre, other: self.stroke}, "T_world_object": T0}
        s = sol["pk"]
        if not s.ok[i].any():
            return GraspCheck(arm, [], w, G, "pk_ik")
        br = self._free_branches(arm, s.q[i], s.ok[i], state, ctx)
        if not br:
            self._blocked("pk_collision", arm, self._likeliest(arm, s, i), state, ctx)
            return GraspCheck(arm, [], w, G, "pk_collision")
        br.sort(key=lambda q: l1(q, home[arm]))
        if not self.check_pre_poses:
            return GraspCheck(arm, br, w, G)
        ctx_lift = {"width": {arm: w, other: self.stroke}, "held": Held(arm, G)}
        # the fingers closed on the object at the pick (the lift starts there): pads that
        # close past a support plate's edge or into a bin wall are caught here, not by motion
        good, pre = [], []
        for q in br:
            if not self._free(arm, q, state, ctx_lift):
                continue
            q_pre = self._nearest_free(arm, sol["prepick"], i, q, state, ctx)
            if q_pre is None:
                continue
            if any(
                self._nearest_free(arm, s_up, i, q, state, ctx_lift) is not None
                for s_up in sol["lift"]
            ):
                good.append(q)
                pre.append({"prepick": q_pre})
        if not good:
            return GraspCheck(arm, [], w, G, "pk_pre")
        return GraspCheck(arm, good, w, G, pre=pre)

    def place_check(
        self, arm: str, other: str, i: int, sol: dict, T_pl: np.ndarray, direct: bool = False,
        T_object: np.ndarray | None = None,
    ) -> GraspCheck:  # fmt: skip
        """Place of grasp i (world pose T_pl) by arm, the other arm at home, the object placed
        at T_object (default: the task's target pose). direct: when no
        branch has a free pre-place and retreat, one whose place is free holding the object
        and released (at one of the motion's release openings) will do: the motion then
        plans its move to the place itself and leaves without the retreat (a target so
        near the arm's own base that backing off along the approach is out of its reach)."""
        home = self.home
        T1 = self.T1 if T_object is None else T_object
        G = np.linalg.inv(T_pl) @ T1
        w = held_width(G, self.P)
        pre = pregrasp_width(w, self.motion, self.stroke)
        state = {other: home[other]}
        ctx = {"width": {arm: pre, other: self.stroke}, "T_world_object": T1}
        s = sol["pl"]
        if not s.ok[i].any():
            return GraspCheck(arm, [], w, G, "pl_ik")
        br = self._free_branches(arm, s.q[i], s.ok[i], state, ctx)
        if not br:
            self._blocked("pl_collision", arm, self._likeliest(arm, s, i), state, ctx)
            return GraspCheck(arm, [], w, G, "pl_collision")
        if not self.check_pre_poses:
            return GraspCheck(arm, br, w, G)
        c = self.motion
        held = {"width": {arm: w, other: self.stroke}, "held": Held(arm, G)}
        T_placed = T1.copy()
        T_placed[2, 3] += c.place_clearance
        released = {
            "width": {arm: min(self.stroke, w + c.release_clearance), other: self.stroke},
            "T_world_object": T_placed,
        }
        good, pre = [], []
        for q in br:
            q_pre = self._nearest_free(arm, sol["preplace"], i, q, state, held)
            if q_pre is None:
                continue
            q_at = self._nearest_free(arm, sol["place"], i, q, state, held)
            if q_at is None:
                continue
            if self._nearest_free(arm, sol["pl_retreat"], i, q, state, released) is not None:
                good.append(q)
                pre.append({"preplace": q_pre, "place": q_at})
        if not good and direct:
            opened = [
                {**released, "width": {arm: wr, other: self.stroke}}
                for wr in release_widths(w, c, self.stroke)
            ]
            for q in br:
                q_at = self._nearest_free(arm, sol["place"], i, q, state, held)
                if q_at is not None and any(self._free(arm, q_at, state, o) for o in opened):
                    good.append(q)
                    pre.append({"place": q_at})
            if good:
                return GraspCheck(arm, good, w, G, direct=True, pre=pre)
        if not good:
            return GraspCheck(arm, [], w, G, "pl_pre")
        return GraspCheck(arm, good, w, G, pre=pre)

    # --- per tuple ---------------------------------------------------------------------
    def _handover_release(self, H, R, q_ho, q_rg, w_pk, w_pl, G_pk, G_pl) -> float | None:
        """At the handover (H at q_ho, R at q_rg): both grippers closed on the object (R has
        gripped, H still holds), then H's release opening with R holding: the first free of
        the motion's release_widths -> that opening, or None when the grippers touch (the
        fingers of the two grippers side by side on a small object)."""
        q = {H: q_ho, R: q_rg}
        self.checker.set_state(q, width={H: w_pk, R: w_pl}, held=Held(H, G_pk))
        if self.checker.collides():
            return None
        for w in release_widths(w_pk, self.motion, self.stroke):
            self.checker.set_state(q, width={H: w, R: w_pl}, held=Held(R, G_pl))
            if not self.checker.collides():
                return w
        return None

    def _first_free(self, arm, sol, j, q_ref, state, ctx, n: int = 1, tries: int = 8,
                    near: float | None = None) -> list:  # fmt: skip
        """Up to n free IK branches of row j among the `tries` nearest q_ref (checked nearest
        first); near: only branches within this wrapped L1 [rad] of q_ref."""
        ok = np.flatnonzero(sol.ok[j])
        if near is not None:
            ok = ok[wrapped_l1(sol.q[j, ok], q_ref) <= near]
        out = []
        order = ok[np.argsort([l1(sol.q[j, b], q_ref) for b in ok], kind="stable")]
        for k in order[:tries]:
            if self._free(arm, sol.q[j, k], state, ctx):
                out.append(sol.q[j, k])
                if len(out) == n:
                    break
        return out

    def tuple_check(self, H, R, pick: GraspCheck, place: GraspCheck, G_pk, ho_sol, j,
                    rg_sol, prerg_sol, ret_sol=None, fast: bool = False,
                    mid_sol=None):  # fmt: skip
        """Handover, regrasp (+ pre-regrasp) and the holding arm's retreat for a tuple whose
        pick and place passed: -> (key configurations, None) or (None, lost stage).
        ho_sol, rg_sol, prerg_sol, ret_sol: IK solutions (row j) of HO (holding arm), RG,
        pre-RG (receiving arm) and the HO retreat (holding arm). fast: check branches in
        order of joint travel and stop at the first free ones (the two HO branches nearest
        PK, the RG branch nearest PL, the pre-RG branch nearest RG) instead of all of them,
        at most the 3 RG and 2 pre-RG branches nearest: the same stages, about 5x fewer
        collision checks, possibly other branches."""
        if fast:
            return self._tuple_fast(H, R, pick, place, ho_sol, j, rg_sol, prerg_sol, ret_sol,
                                    mid_sol)  # fmt: skip
        home = self.home
        held = Held(H, G_pk)
        w_pk, w_pl = pick.width, place.width
        pre_R = pregrasp_width(w_pl, self.motion, self.stroke)
        ctx_ho = {"width": {H: w_pk, R: self.stroke}, "held": held}
        if not ho_sol.ok[j].any():
            return None, "ho_ik"
        br_ho = self._free_branches(H, ho_sol.q[j], ho_sol.ok[j], {R: home[R]}, ctx_ho)
        if not br_ho:
            k = int(np.flatnonzero(ho_sol.ok[j])[0])
            self._blocked("ho_collision", H, ho_sol.q[j, k], {R: home[R]}, ctx_ho)
            return None, "ho_collision"
        if not rg_sol.ok[j].any():
            return None, "rg_ik"
        # branches as the motion will travel them (joint space, not wrapped: the IK gives
        # each angle's representative nearest home, and the arm moves through the
        # difference): PK nearest home, HO nearest PK, RG checked against the two HO
        # branches nearest PK
        q_pk = pick.branches[0]
        br_ho.sort(key=lambda q: l1(q, q_pk))
        ctx_rg = {"width": {H: w_pk, R: pre_R}, "held": held}
        best = None
        for q_ho in br_ho[:2]:
            br_rg = self._free_branches(R, rg_sol.q[j], rg_sol.ok[j], {H: q_ho}, ctx_rg)
            br_pre = self._free_branches(R, prerg_sol.q[j], prerg_sol.ok[j], {H: q_ho}, ctx_rg)
            if br_rg and br_pre:
                best = (q_ho, br_rg, br_pre)
                break
        if best is None:
            return None, "rg_collision"
        q_ho, br_rg, br_pre = best
        # receiving arm: the least travel RG -> PL (the method's smoothness, Traj delta), then
        # home -> pre-RG -> RG as the tie-breaker (measured on the paper table: minimising the
        # plain sum raised Traj delta by ~1.3 rad for ~0.4 rad less travel to the handover)
        ranked = sorted(
            (
                (p, a, b)
                for p in br_pre
                for a in br_rg
                for b in place.branches
                if wrapped_l1(p, a) <= BRANCH_NEAR
            ),  # fmt: skip
            key=lambda t: l1(t[1], t[2]) + 0.1 * (l1(home[R], t[0]) + l1(t[0], t[1])),
        )
        w_rel = None
        for cand in ranked:
            if not self._approach_free(R, mid_sol, j, cand[1], {H: q_ho}, ctx_rg):
                continue
            w_rel = self._handover_release(H, R, q_ho, cand[1], w_pk, w_pl, G_pk, place.G)
            if w_rel is not None:
                q_prerg, q_rg, q_pl = cand
                break
        if w_rel is None:
            return None, "rg_collision"
        if self.check_pre_poses and ret_sol is not None:
            # after the handover: R holds the object at RG, H opened backs off from HO
            ctx_ret = {"width": {H: w_rel, R: w_pl}, "held": Held(R, place.G)}
            if self._nearest_free(H, ret_sol, j, q_ho, {R: q_rg}, ctx_ret) is None:
                return None, "ho_pre"
        return self._configs(pick, place, q_pk, q_ho, q_prerg, q_rg, q_pl), None

    @staticmethod
    def _configs(pick, place, q_pk, q_ho, q_prerg, q_rg, q_pl) -> dict:
        """Every configuration checked for a tuple: pose -> (6,) (planner.handoff names)."""
        q = {"pk": q_pk, "ho": q_ho, "prerg": q_prerg, "rg": q_rg, "pl": q_pl}
        return pick.pre_for(q_pk) | place.pre_for(q_pl) | q

    def _approach_free(self, R, mid_sol, j, q_rg, state, ctx) -> bool:
        """The regrasp approach halfway between pre-RG and RG is free (on RG's branch);
        True when not checked (mid_sol None)."""
        if mid_sol is None or not self.check_pre_poses:
            return True
        return self._nearest_free(R, mid_sol, j, q_rg, state, ctx) is not None

    def _tuple_fast(self, H, R, pick, place, ho_sol, j, rg_sol, prerg_sol, ret_sol,
                    mid_sol=None):  # fmt: skip
        home = self.home
        held = Held(H, pick.G)
        w_pk, w_pl = pick.width, place.width
        q_pk = pick.branches[0]
        ctx_ho = {"width": {H: w_pk, R: self.stroke}, "held": held}
        if not ho_sol.ok[j].any():
            return None, "ho_ik"
        br_ho = self._first_free(H, ho_sol, j, q_pk, {R: home[R]}, ctx_ho, n=2)
        if not br_ho:
            return None, "ho_collision"
        if not rg_sol.ok[j].any():
            return None, "rg_ik"
        ctx_rg = {"width": {H: w_pk, R: pregrasp_width(w_pl, self.motion, self.stroke)},
                  "held": held}  # fmt: skip
        best = None
        for q_ho in br_ho:
            for q_pl in place.branches[:2]:
                br_rg = self._first_free(R, rg_sol, j, q_pl, {H: q_ho}, ctx_rg, n=2, tries=3)
                for q_rg in br_rg:
                    if not self._approach_free(R, mid_sol, j, q_rg, {H: q_ho}, ctx_rg):
                        continue
                    w_rel = self._handover_release(H, R, q_ho, q_rg, w_pk, w_pl, pick.G, place.G)
                    if w_rel is None:
                        continue
                    br_pre = self._first_free(R, prerg_sol, j, q_rg, {H: q_ho}, ctx_rg,
                                              tries=2, near=BRANCH_NEAR)  # fmt: skip
                    if br_pre:
                        best = (q_ho, q_rg, br_pre[0], q_pl, w_rel)
                        break
                if best is not None:
                    break
            if best is not None:
                break
        if best is None:
            return None, "rg_collision"
        q_ho, q_rg, q_prerg, q_pl, w_rel = best
        if self.check_pre_poses and ret_sol is not None:
            ctx_ret = {"width": {H: w_rel, R: w_pl}, "held": Held(R, place.G)}
            if self._nearest_free(H, ret_sol, j, q_ho, {R: q_rg}, ctx_ret) is None:
                return None, "ho_pre"
        return self._configs(pick, place, q_pk, q_ho, q_prerg, q_rg, q_pl), None

    # --- the method's filter: N tuples -----------------------------------------------------
    def run(self, pk, ho, rg, pl, roles: tuple[str, str] | None = None) -> FilterResult:
        """pk, ho, rg, pl: (N, 4, 4) world key poses (numpy); roles: (holding, receiving)
        (default: the cell config's)."""
        N = len(pk)
        H, R = roles or (self.H, self.R)
        self.blockers = {}
        pp = pre_poses({"pk": pk, "ho": ho, "rg": rg, "pl": pl}, self.motion)
        s_pk, s_pl = self.pick_ik(H, pk), self.place_ik(R, pl)
        s_ho, s_rg = self._ik(H, ho), self._ik(R, rg)
        s_prerg, s_ret = self._ik(R, pp["prerg"]), self._ik(H, pp["ho_retreat"])
        s_mid = self._ik(R, pp["prerg_mid"])
        res = FilterResult(feasible=np.zeros(N, bool), lost={s: 0 for s in STAGES})
        for i in range(N):
            pick = self.pick_check(H, R, i, s_pk, pk[i])
            if not pick.ok:
                res.lost[pick.lost] += 1
                continue
            place = self.place_check(R, H, i, s_pl, pl[i])
            if not place.ok:
                res.lost[place.lost] += 1
                continue
            q, lost = self.tuple_check(H, R, pick, place, pick.G, s_ho, i, s_rg, s_prerg, s_ret,
                                       mid_sol=s_mid)  # fmt: skip
            if q is None:
                res.lost[lost] += 1
                continue
            res.feasible[i] = True
            res.q[i] = q
        res.blockers = self.blockers
        return res
