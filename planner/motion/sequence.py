"""The full bimanual sequence: pick -> handover -> regrasp -> place, as a timed Plan.

Holding arm H and receiving arm R (the tuple's roles):

    H: home -> pre-pick -> pick (approach) -> grip -> handover pose (direct, else via lift)
    R: home -> pre-regrasp -> regrasp (approach) -> grip;  H: release -> retreat -> home
    R: -> place (direct, else via pre-place and approach) -> release -> retreat -> home

Motion plans from the configurations the selection chose (`ChosenTuple.q`, planner.handoff):
each is refined on the model on its own branch and never replaced silently. Where motion
has to deviate (the selection gave no configuration for a pose, a given pre-pose or place
does not converge on the model, another regrasp branch because the path search finds no way to the
chosen one, the holding arm stepping aside for the receiving arm's way home, a retreat
skipped) the result says so: `MotionResult.sources` (pose -> "selection" or "motion") and
`MotionResult.fallbacks` (what, and why), both written into the plan.

The segments (free moves, approaches, parallel moves, grips) are planner.motion.segments.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from planner.handoff import (
    ChosenTuple,
    KeyPoses,
    Roles,
    held_width,
    offset_pose,
    pre_poses,
    pregrasp_width,
)
from planner.motion.segments import MotionError, Segments, coarse_first
from planner.motion.timing import Trajectory

#: [rad] shoulder-pan turns of the holding arm, from home, tried (in the order that takes
#: its tool farthest from the other arm's base) when the receiving arm finds no way home past
#: it after the place (SequencePlanner._way_home)
ASIDE_PAN = (0.8, -0.8, 1.6, -1.6)
#: [rad] shoulder-pan turns of the idle arm, from home, tried for a one-arm plan it blocks
#: (MotionConfig.idle_aside; the two that take its tool farthest from the work, in that order)
IDLE_ASIDE_PAN = (0.8, -0.8, 1.6, -1.6)
IDLE_ASIDE_TRIES = 2
#: given configurations motion must use as they are: the tuple fails when one does not hold
#: on the model (the pre-pick, pre-place and place are solved again, recorded as fallbacks)
STRICT = ("pk", "ho", "prerg", "rg")


@dataclass
class MotionResult:
    phases: list
    key_configs: dict[str, dict[str, np.ndarray]]  #: pose -> {arm: (6,)} where the arm was
    q_start: dict[str, np.ndarray]
    planners: dict[str, str] = field(default_factory=dict)  #: segment -> straight/rrtconnect
    time_s: float = 0.0
    roles: Roles = Roles("left", "right")
    checks: dict = field(default_factory=dict)  #: exact / sphere-checked / rejected counts
    blocked: dict = field(default_factory=dict)  #: segment -> what blocked its straight move
    #: pose -> "selection" (the tuple's configuration, refined) or "motion" (solved here)
    sources: dict[str, str] = field(default_factory=dict)
    fallbacks: list[dict] = field(default_factory=list)  #: {"what", "reason"} in plan order


class SequencePlanner(Segments):
    """Plans one ChosenTuple (or bare KeyPoses, the cell's roles, every configuration
    solved here) into a MotionResult."""

    #: (idle arm, its aside configuration) while a one-arm plan is made with it aside
    _aside: tuple | None = None

    def _short_lift(self, arm: str, T_pk: np.ndarray, q_ho: np.ndarray, heights,
                    dest: str = "handover") -> tuple | None:  # fmt: skip
        """Lift by the first of `heights` [m] from which the straight joint move to q_ho is
        free (the lift itself a free joint move within the tool speed); adds the lift and
        returns the timed move to HO for parallel(), or None (nothing added)."""
        for h in heights:
            T_up = offset_pose(T_pk, up=h)
            try:
                q_up = self.key_config(arm, T_up, f"lift {h * 100:.0f} cm")
            except MotionError:
                continue
            up = self.straight(arm, q_up, f"{arm} lift", tcp=True)
            if up is None:
                continue
            with self.arms_at({arm: q_up}):
                to_ho = self.straight(arm, q_ho, f"{arm} lift -> {dest}")
            if to_ho is not None:
                self.planners[f"{arm} lift"] = f"joint, {h * 100:.0f} cm"
                self._add_motion("lift", f"{arm} lift", {arm: up})
                self.planners[f"{arm} lift -> {dest}"] = "straight"
                return (arm, to_ho, f"{arm} lift -> {dest}")
        return None

    def _lift_or_extract(self, arm: str, T_pk, pp: dict, q_ho, dest: str = "handover") -> tuple:
        """The full lift; when it collides (a ceiling, a shelf over the object), the first
        free of: the pick extracted back along its approach (pre_poses()["extract"]), the
        shorter lifts; each followed by a planned move to q_ho (parallel())."""
        name = f"{arm} lift"
        tries = [("lift", pp["lift"], False, f"{arm} lift -> {dest}")]
        tries.append(("extract", pp["extract"], False, f"{arm} extract -> {dest}"))
        hs = sorted(self.cfg.lift_heights, reverse=True)
        for h, T_up in zip(hs, pp["short_lifts"], strict=True):
            tries.append((f"lift {h * 100:.0f} cm", T_up, False, tries[0][3]))
        first_err = None
        for what, T1, line, to_ho in tries:
            try:
                self.cartesian(arm, T_pk, T1, "lift", name, line=line)
            except MotionError as e:
                first_err = first_err or e
                continue
            if what != "lift":
                self.planners[name] = f"{self.planners.get(name, '')}, {what}".lstrip(", ")
            return (arm, q_ho, to_ho)
        raise first_err

    def retreat(self, arm: str, T0, T1, name: str) -> None:
        """A retreat after a release (no line needed); when blocked (the other gripper next to
        the fingers, the arm's own wrist within clearance), no retreat: the free move that
        follows leaves from here instead (checked like every move)."""
        try:
            self.cartesian(arm, T0, T1, "retreat", name, line=False)
        except MotionError as e:
            self.planners[name] = f"skipped ({e})"
            self._fallback(name, f"retreat skipped: {e}")

    def _way_home(self, H: str, R: str) -> None:
        """R home after the place. When no path exists with H at home (R placed across the
        cell, beside H's base: suite_medium_17's placing arm has H's upper arm in every way
        back), H steps aside first: turned about its base (ASIDE_PAN, the turn that takes
        its tool farthest from R's base first), R goes home past it, H goes back home;
        each a free move of one arm, checked with the other where it is."""
        home = self.scene.cell.home
        try:
            self._add_motion("move", f"{R} -> home", {R: self.move(R, home(R), "R home")})
            return
        except MotionError as e:
            first = e
        base = self.scene.cell.T_world_base(R)[:3, 3]
        asides = [home(H) + np.r_[d, np.zeros(5)] for d in ASIDE_PAN]
        asides.sort(key=lambda q: -float(np.linalg.norm(self._tcp(H, q)[0][0] - base)))
        for q_aside in asides:
            q_before, phases = dict(self.q), len(self.phases)
            try:
                self._add_motion("move", f"{H} aside", {H: self.move(H, q_aside, "H aside")})
                self._add_motion("move", f"{R} -> home", {R: self.move(R, home(R), "R home")})
                self._add_motion("move", f"{H} -> home", {H: self.move(H, home(H), "H back")})
            except MotionError:
                self.q, self.phases[phases:] = q_before, []
                continue
            aside = f"{H} aside, pan {q_aside[0] - home(H)[0]:+.1f} rad"
            self.planners["R home"] += f" ({aside})"
            self._fallback(f"{R} -> home", f"{aside}: with {H} at home, {first}")
            self.failed_segment = None  # recovered, as the regrasp fallback records it
            return
        raise first

    def _to_handover(self, key: KeyPoses, q_ho, q_prerg, pp) -> None:
        """H from the pick to HO (directly when free, else via a lift) while R goes from
        home to the pre-regrasp."""
        H, R, c = self.H, self.R, self.cfg
        to_ho = self.straight(H, q_ho, f"{H} pick -> handover") if c.direct else None
        if to_ho is not None:
            self.planners[f"{H} pick -> handover"] = "straight (direct)"
            first = (H, to_ho, f"{H} pick -> handover")
        else:  # a short lift that frees the straight move to HO, else the full lift
            first = self._short_lift(H, key.pk, q_ho, c.lift_heights)
            if first is None:  # the full lift, else extracted along the approach (a ceiling)
                first = self._lift_or_extract(H, key.pk, pp, q_ho)
        self.parallel(first, (R, q_prerg, f"{R} home -> pre-regrasp"), "both arms to the handover")

    # --- the sequence --------------------------------------------------------------------
    def plan(self, chosen: ChosenTuple | KeyPoses) -> MotionResult:
        """The timed sequence through the tuple's key poses, from its configurations; a
        composite's parts one after the other (each from home to home, the object where the
        part before left it). A one-arm tuple whose straight moves the idle arm blocked is
        planned again with the idle arm aside (cfg.idle_aside), the shorter plan kept."""
        self._aside = None
        res = self._plan(chosen)
        t = self._as_tuple(chosen)
        blocked_by_idle = any("robot-robot" in v for v in res.blocked.values())
        if not (self.cfg.idle_aside and len(t.parts) == 1 and t.strategy == "direct"
                and blocked_by_idle):  # fmt: skip
            return res
        A = t.roles[0]
        idle, home = self._other(A), self.scene.cell.home
        keys = t.key_poses
        work = 0.5 * (keys.pk[:3, 3] + keys.pl[:3, 3])
        asides = [home(idle) + np.r_[d, np.zeros(5)] for d in IDLE_ASIDE_PAN]
        asides.sort(key=lambda q: -float(np.linalg.norm(self._tcp(idle, q)[0][0] - work)))
        best, tried = res, []
        for q_aside in asides[:IDLE_ASIDE_TRIES]:
            self._aside = (idle, q_aside)
            try:
                alt = self._plan(chosen)
            except MotionError as e:
                tried.append(f"pan {q_aside[0] - home(idle)[0]:+.1f}: {e}")
                continue
            finally:
                self._aside = None
            d_best, d_alt = (sum(ph.duration for ph in r.phases) for r in (best, alt))
            tried.append(f"pan {q_aside[0] - home(idle)[0]:+.1f}: {d_alt:.2f} s")
            if d_alt < d_best - 1e-9:
                best = alt
        note = f"{idle} aside tried ({'; '.join(tried)}); with it at home " + (
            f"{sum(ph.duration for ph in res.phases):.2f} s"
        )
        best.planners["idle aside"] = ("kept: " if best is not res else "not kept: ") + note
        return best

    def _plan(self, chosen: ChosenTuple | KeyPoses) -> MotionResult:
        t = self._as_tuple(chosen)
        t0 = time.perf_counter()
        st0 = self._stats()
        parts = t.parts
        self.H, self.R = parts[0].roles
        self._reset_state()
        q_start = {a: q.copy() for a, q in self.q.items()}
        keys: dict[str, dict[str, np.ndarray]] = {}
        sources: dict[str, str] = {}
        for k, part in enumerate(parts):
            suffix = "" if k == 0 else f".{k + 1}"
            stages = ("pick" if k == 0 else "repick",
                      "place" if k == len(parts) - 1 else "setdown")  # fmt: skip
            part_keys = self._plan_part(part, stages, first=k == 0)
            keys |= {f"{pose}{suffix}": v for pose, v in part_keys.items()}
            sources |= {f"{pose}{suffix}": v for pose, v in self.sources.items()}
        if self.cfg.blend:
            self._blend(q_start)
        if self.cfg.held_use_max is not None:
            self._held_limit(q_start)
        if self.cfg.profile != "default":  # a named preset (MotionConfig.fast): recorded
            self.planners["profile"] = self.cfg.profile
        st1 = self._stats()
        return MotionResult(
            self.phases, keys, q_start, self.planners, time.perf_counter() - t0,
            Roles(parts[0].roles.holding, parts[-1].roles.receiving),
            {k: st1[k] - st0.get(k, 0) for k in st1}, dict(self.blocked), sources,
            list(self.fallbacks),
        )  # fmt: skip

    def _plan_part(self, t: ChosenTuple, stages: tuple[str, str], first: bool) -> dict:
        """One part (a plain tuple) from home to home, appended to the phases: its key
        configurations (pose -> {arm: (6,)}). stages: the stage of its first grip and of its
        last release. The arms start where the part before left them (home), the object
        where it rests (its start pose)."""
        self.H, self.R = t.roles
        if not first:
            self._next_part()
        self.chosen = t
        self.sources = {}
        task = self.scene.task
        self.T_from, self.T_to = t.objects or (task.T_world_object_init,
                                               task.T_world_object_target)  # fmt: skip
        self.T_obj = np.array(self.T_from, float)
        H, R = self.H, self.R
        key, pp = t.key_poses, pre_poses(t.key_poses, self.cfg)
        keys: dict[str, dict[str, np.ndarray]] = {}
        self._open_for_grasps(key, one_arm=t.strategy == "direct")
        self._pick(key, pp, keys, stages[0])
        if t.strategy == "direct":
            self._transfer(key, pp, keys)
        else:
            self._handover(key, pp, keys)
            self._place(key, pp, keys)
        what = "place" if stages[1] == "place" else "set down"
        self.release(R, f"{R} release ({what})", stage=stages[1])
        self.retreat(R, pp["place"], pp["pl_retreat"], f"{R} retreat")
        if t.strategy == "direct" and self._aside is not None:  # both home together
            idle, home = self._aside[0], self.scene.cell.home
            self.parallel((R, home(R), f"{R} -> home"), (idle, home(idle), f"{idle} back"),
                          f"{R} -> home, {idle} back")  # fmt: skip
        elif t.strategy == "direct":
            self._add_motion("move", f"{R} -> home", {R: self.move(R, self.scene.cell.home(R),
                                                                   "R home")})  # fmt: skip
        else:
            self._way_home(H, R)
        return keys

    def _blend(self, q_start: dict) -> None:
        """Consecutive motion phases merged into blended ones where that is free
        (planner.motion.blend); each merge recorded in planners ("blend N": the phases, the
        time before and after)."""
        from planner.motion.blend import Blender

        b = Blender(self, q_start)
        self.phases = b.run(self.phases, self._contexts)
        for k, m in enumerate(b.blends):
            self.planners[f"blend {k + 1}"] = (
                f"{' + '.join(m['phases'])}: {m['before_s']:.3f} -> {m['after_s']:.3f} s"
            )
        if b.refused:
            self.planners["not blended"] = "; ".join(dict.fromkeys(b.refused))

    def _held_limit(self, q_start: dict) -> None:
        """Each phase in which an arm holds the object slowed down where the object would
        load its grip past MotionConfig.held_use_max (planner.motion.held), each slowed phase
        checked again at every 2 ms sample (collisions in its context, the joint range and
        the speed, acceleration and jerk limits); recorded in planners ("held limit")."""
        from planner.motion.blend import joints_ok
        from planner.motion.held import HeldLimit, HeldLimitError, held_phases

        hl = HeldLimit(self, self.cfg.held_use_max)
        self.held_limit = hl
        q = {a: np.asarray(v, float).copy() for a, v in q_start.items()}
        spans = dict(held_phases(self.phases, self._grips))
        for i, ph in enumerate(self.phases):
            if i in spans:
                entry = self._contexts.get(id(ph))
                if entry is None or entry[0] is not ph:
                    raise MotionError(f"segment '{ph.name}': no check context for the held "
                                      "object's limit")  # fmt: skip
                ctx, arms = entry[1], ph.arms
                free = self.checker.arm_free_fn(arms if len(arms) > 1 else arms[0], dict(q),
                                                **ctx)  # fmt: skip

                def accept(p, arms=arms, free=free):
                    if not all(joints_ok(p.t, p.q[a], p.qd[a], self.vmax, self.amax, self.jmax)
                               for a in arms):  # fmt: skip
                        return False
                    return all(free(*(p.q[a][j] for a in arms)) for j in coarse_first(len(p.t)))

                try:
                    self.phases[i] = hl.limit(ph, spans[i], accept)
                except HeldLimitError as e:
                    raise MotionError(f"held-object limit: {e}") from None
            for a in self.phases[i].arms if self.phases[i].is_motion else ():
                q[a] = self.phases[i].q[a][-1].copy()
        peaks = [hl.peak(self.phases[i], h) for i, h in held_phases(self.phases, self._grips)]
        self.planners["held limit"] = (
            f"use <= {hl.use_max:.2f} (peak {max(peaks, default=0.0):.3f}); "
            + ("; ".join(f"{s['name']}: {s['before_s']:.3f} -> {s['after_s']:.3f} s (use "
                         f"{s['before']:.3f} -> {s['after']:.3f})" for s in hl.scaled)
               or "no phase slowed")
        )  # fmt: skip

    def _as_tuple(self, chosen) -> ChosenTuple:
        if isinstance(chosen, ChosenTuple):
            return chosen
        cell = self.scene.cell
        return ChosenTuple(KeyPoses.of(chosen), Roles(cell.holding_arm, cell.receiving_arm))

    def _stats(self) -> dict:
        return dict(self.checker.stats) | {f"sphere_{k}": v for k, v in self.pre.stats.items()}

    def _config(self, pose: str, T, name: str, q_ref=None, required: bool = True):
        """The configuration of pose's arm at T: the tuple's (refined on the model, its
        branch) when it has one, else (or, outside STRICT, when that one does not hold here:
        a recorded fallback) the IK branch nearest q_ref. required=False: None when none is
        found."""
        arm, q = self.chosen.config(pose)
        if q is not None:
            try:
                out = self.key_config(arm, T, name, q_given=q)
                self.sources[pose] = "selection"
                return out
            except MotionError as e:
                if pose in STRICT:
                    raise
                self._fallback(pose, f"the selection's configuration does not hold ({e}): "
                                     "solved again")  # fmt: skip
        try:
            out = self.key_config(arm, T, name, q_ref=q_ref)
        except MotionError:
            if required:
                raise
            return None
        self.sources[pose] = "motion"
        return out

    def _open_for_grasps(self, key: KeyPoses, one_arm: bool = False) -> None:
        """Each gripper opened just enough for its grasp (clear of neighbours in a bin); one
        arm: only its gripper, for the pick."""
        uses = ((self.H, key.pk, self.T_from, "pick"),
                (self.R, key.pl, self.T_to, "regrasp"))  # fmt: skip
        for arm, T_g, T_o, what in uses[: 1 if one_arm else 2]:
            w = held_width(np.linalg.inv(T_g) @ T_o, self.P_object)
            self.release(arm, f"{arm} open for {what}", pregrasp_width(w, self.cfg, self.open_w))

    def _pick(self, key: KeyPoses, pp: dict, keys: dict, stage: str = "pick") -> None:
        """H home -> pre-pick -> approach -> grip (stage: "pick", or "repick" for what an
        earlier part set down)."""
        H = self.H
        q_pk = self._config("pk", key.pk, "pk")
        q_prepick = self._config("prepick", pp["prepick"], "pre-pick", q_ref=q_pk)
        keys["prepick"] = {H: q_prepick}
        if self._aside is not None:  # the idle arm aside meanwhile
            idle, q_aside = self._aside
            self.parallel((H, q_prepick, f"{H} home -> pre-pick"),
                          (idle, q_aside, f"{idle} aside"),
                          f"{H} home -> pre-pick, {idle} aside")  # fmt: skip
        else:
            self._add_motion("move", f"{H} home -> pre-pick",
                             {H: self.move(H, q_prepick, "pre-pick")})  # fmt: skip
        self.cartesian(H, pp["prepick"], key.pk, "approach", f"{H} approach pick", q_end=q_pk)
        what = "pick" if stage == "pick" else "pick up again"
        self.grip(H, key.pk, f"{H} grip ({what})", stage=stage)
        keys["pk"] = {H: self.q[H].copy()}  # where the arm is (the turns it took there)

    def _handover(self, key: KeyPoses, pp: dict, keys: dict) -> None:
        """H to HO while R goes to the pre-regrasp (another RG branch from home, recorded,
        when the path search finds no way to the chosen one's), R's approach and grip, H's
        release and retreat."""
        H, R, c = self.H, self.R, self.cfg
        with self.arms_at():
            q_ho = self._config("ho", key.ho, "ho")
            self.q[H] = q_ho
            q_rg = self._config("rg", key.rg, "rg")
            q_prerg = self._config("prerg", pp["prerg"], "pre-regrasp", q_ref=q_rg)
        tried, err = [], None
        for alt in range(1 + c.regrasp_alternatives):
            if alt:  # the path search found no way to the pre-regrasp: the next RG branch
                try:
                    with self.arms_at({H: q_ho}):
                        q_rg = self.key_config(R, key.rg, "rg", q_ref=self.scene.cell.home(R),
                                               exclude=tried)  # fmt: skip
                        q_prerg = self.key_config(R, pp["prerg"], "pre-regrasp", q_ref=q_rg)
                except MotionError:
                    raise err from None
            tried.append(q_rg)
            mark = (len(self.phases), dict(self.planners))
            try:
                with self.arms_at():
                    self._to_handover(key, q_ho, q_prerg, pp)
                    reached = dict(self.q)
                self.q = reached
            except MotionError as e:
                if self.failed_segment != f"{R} home -> pre-regrasp":
                    raise
                err, self.failed_segment = e, None
                del self.phases[mark[0] :]
                self.planners = mark[1]
                continue
            if alt:
                self.planners[f"{R} regrasp branch"] = f"alternative {alt} (from home)"
                self.sources["rg"] = self.sources["prerg"] = "motion"
                self._fallback("rg", f"regrasp branch {alt} from home: {err}")
            break
        else:
            raise err
        keys["prerg"] = {R: q_prerg}
        self.cartesian(R, pp["prerg"], key.rg, "approach", f"{R} approach regrasp", q_end=q_rg)
        self.handover_release(H, R, key.rg, f"{H} release (handover)")
        keys["ho"], keys["rg"] = {H: self.q[H].copy()}, {R: self.q[R].copy()}
        self.retreat(H, key.ho, pp["ho_retreat"], f"{H} retreat")

    def _place_ways(self, arm: str, pp: dict, straight_name: str) -> tuple:
        """How arm gets to the place, from its configurations (the tuple's, refined): (q at
        the place or None, the straight timed move there when free (MotionConfig.direct) or
        None, q at the pre-place when that straight move is not free, else None). Checked with
        the other arm where it is now."""
        q_ref = self.chosen.q.get("pl")
        q_place = self._config("place", pp["place"], "place", q_ref=q_ref, required=False)
        to_pl = None
        if self.cfg.direct and q_place is not None:
            to_pl = self.straight(arm, q_place, straight_name)
        q_prepl = None
        if to_pl is None:
            q_prepl = self._config("preplace", pp["preplace"], "pre-place", q_ref=q_ref,
                                   required=q_place is None)  # fmt: skip
        return q_place, to_pl, q_prepl

    def _approach_place(self, arm: str, pp: dict, q_place, q_prepl, keys: dict) -> None:
        """From the pre-place, the approach to the place; none (recorded) where there is no
        free pre-place and the move went into the place itself."""
        if q_prepl is not None:
            keys["preplace"] = {arm: q_prepl}
            self.cartesian(arm, pp["preplace"], pp["place"], "approach", f"{arm} approach place",
                           q_end=q_place)  # fmt: skip
        else:
            self._fallback("preplace", "no free pre-place: a planned move into the place")
        keys["pl"] = {arm: self.q[arm].copy()}

    def _transfer(self, key: KeyPoses, pp: dict, keys: dict) -> None:
        """One arm from the pick to the place (the other stays home): the straight joint move
        when free, else off the support (a short lift that frees the move, the full lift, or
        extracted along the approach) and a free move to the pre-place, then the approach; a
        planned move into the place itself where no pre-place is free (recorded)."""
        A, c = self.H, self.cfg
        q_place, to_pl, q_prepl = self._place_ways(A, pp, f"{A} pick -> place")
        if to_pl is not None:
            self.planners[f"{A} pick -> place"] = "straight (direct)"
            self._add_motion("move", f"{A} pick -> place", {A: to_pl})
            keys["pl"] = {A: self.q[A].copy()}
            return
        goal, dest = (q_prepl, "pre-place") if q_prepl is not None else (q_place, "place")
        first = self._short_lift(A, key.pk, goal, c.lift_heights, dest)
        if first is None:  # the full lift, else extracted along the approach (a ceiling)
            first = self._lift_or_extract(A, key.pk, pp, goal, dest)
        _, g, name = first
        tr = g if isinstance(g, Trajectory) else self.move(A, g, name)
        self._add_motion("move", name, {A: tr})
        self._approach_place(A, pp, q_place, q_prepl, keys)

    def _place(self, key: KeyPoses, pp: dict, keys: dict) -> None:
        """H home while R goes to the place: directly when that straight move is free, else
        via the pre-place and the approach, else a planned move into the place itself. The
        place and pre-place configurations are taken with H at home (where it will be: at its
        retreat pose it can block them), as the filter checks them."""
        H, R = self.H, self.R
        home_H = self.scene.cell.home(H)
        with self.arms_at({H: home_H}):
            q_place, to_pl, q_prepl = self._place_ways(R, pp, f"{R} regrasp -> place")
        home = (H, home_H, f"{H} -> home")
        if to_pl is not None:
            self.planners[f"{R} regrasp -> place"] = "straight (direct)"
            self.parallel(home, (R, to_pl, f"{R} regrasp -> place"), f"{H} home, {R} to place")
            keys["pl"] = {R: self.q[R].copy()}
            return
        if q_prepl is not None:
            self.parallel(home, (R, q_prepl, f"{R} regrasp -> pre-place"),
                          f"{H} home, {R} to pre-place")  # fmt: skip
        else:
            self.parallel(home, (R, q_place, f"{R} regrasp -> place"), f"{H} home, {R} to place")
        self._approach_place(R, pp, q_place, q_prepl, keys)
