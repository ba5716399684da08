"""Segment primitives of the dual-arm sequence: timed free moves, approaches, grips.

`Segments` holds the state of one plan being built (where each arm is, the grippers'
openings, the object held or resting, the phases so far) and adds timed segments to it:

- free moves (`move`): the straight joint move when every 2 ms sample of the timed move is
  collision-free, else a seeded RRT-Connect (planner.motion.rrt; OMPL on request),
  shortcut, then smoothed (a spline through the shortcut waypoints) or stopping at its
  corners, whichever is faster and collision-free at every 2 ms sample;
- short tool moves (`cartesian`: approaches, lifts, retreats): joint-space moves when the
  tool stays within `line_tolerance` of the straight line, else the line tracked with mink;
- two arms together (`parallel`) when the combined motion is collision-free at every sample;
- grips and releases, the key configurations (`key_config`: a given one refined on the
  model, or the IK branch nearest a reference).

Every segment is timed jerk-limited (ruckig) at the UR12e's limits. planner.motion.sequence
composes these into the pick -> handover -> regrasp -> place sequence.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np

from planner.handoff import MotionConfig, held_width, release_widths
from planner.motion.cartesian import CartesianError, line_poses, track_line
from planner.motion.collision import CellChecker, Held
from planner.motion.keyconfig import IKRefiner, KeyConfigError, nearest_turn, solve_key_config
from planner.motion.paths import PathError, plan_path
from planner.motion.precheck import SpherePrecheck
from planner.motion.timing import TimingError, Trajectory, dedupe, time_jerk, time_stops
from planner.plan import SAMPLE_DT, Phase
from twin.cell import ARMS, UR12E_VMAX
from twin.gripper import gripper_geometry
from twin.scene import Scene


class MotionError(RuntimeError):
    """Motion generation failed; str() names the segment and the reason."""


#: where into the first of two moves in turn the second may start (MotionConfig.stagger),
#: earliest first: shares of the first move's duration
STAGGER_SHARES = (0.25, 0.5, 0.75)


def delayed(tr: Trajectory, k: int) -> Trajectory:
    """tr after k 2 ms samples at rest at its start (it starts at rest: the joined
    trajectory is as smooth as tr)."""
    if k <= 0:
        return tr
    z = np.zeros((k, tr.q.shape[1]))
    return Trajectory(
        np.concatenate([np.arange(k) * SAMPLE_DT, k * SAMPLE_DT + tr.t]),
        np.vstack([np.repeat(tr.q[:1], k, 0), tr.q]),
        np.vstack([z, tr.qd]),
        np.vstack([z, tr.qdd]),
    )


def coarse_first(n: int, stride: int = 8) -> np.ndarray:
    """0..n-1 with every stride-th index first: a blocked path is usually found early."""
    coarse = np.arange(0, n, stride)
    return np.concatenate([coarse, np.setdiff1d(np.arange(n), coarse)])


def sampled_segment_check(free, free_many, vmax, amax, jmax):
    """seg_free(a, b) -> bool: every 2 ms sample of the timed straight move a -> b is free
    (free(q) one state, free_many(Q, pre=False) a batch). These are the states the
    corner-stopping timing (time_stops) of a path through a, b visits, so a path whose
    segments pass this check is free at every sample of that timing by construction: the
    path check and the timed check are the same check. Memoised per segment."""
    memo: dict = {}

    def seg_free(a, b) -> bool:
        key = (np.asarray(a, float).tobytes(), np.asarray(b, float).tobytes())
        if key not in memo:
            W = dedupe(np.array([a, b], float))
            memo[key] = bool(
                free(W[0])
                if len(W) == 1
                else free_many(time_jerk(W, vmax, amax, jmax).q, pre=False)
            )
        return memo[key]

    return seg_free


class Segments:
    def __init__(self, scene: Scene, P_object: np.ndarray, cfg: MotionConfig | None = None):
        self.scene, self.cfg = scene, cfg or MotionConfig()
        cell = scene.cell
        self.H, self.R = cell.holding_arm, cell.receiving_arm
        self.P_object = P_object
        self.checker = CellChecker(scene)
        self.pre = SpherePrecheck(self.checker)
        self.refiners = {a: IKRefiner(scene, a) for a in ARMS}
        s = self.cfg.speed_scale if self.cfg.speed_scale is not None else cell.speed_scale
        #: the planner's full speed: the published limits less the cell's margin
        self.vfull = UR12E_VMAX * (1.0 - cell.velocity_margin)
        self.vmax = self.vfull * s
        self.amax = np.asarray(
            self.cfg.accel_limits if self.cfg.accel_limits is not None else cell.accel_limits,
            float,
        )
        self.jmax = np.asarray(
            self.cfg.jerk_limits if self.cfg.jerk_limits is not None else cell.jerk_limits,
            float,
        )
        self.v_tcp = self.cfg.cartesian_speed or cell.cartesian_speed
        self.open_w = self.cfg.open_width or gripper_geometry().stroke
        self.grip_force = gripper_geometry().max_force
        self.T_obj = scene.task.T_world_object_init.copy()

    # --- state ---------------------------------------------------------------------------
    def _reset_state(self):
        cell = self.scene.cell
        # both arms, the holding one first (a one-arm tuple: the other stays at home)
        arms = (self.H, self.R) if self.H != self.R else (self.H, self._other(self.H))
        self.q = {a: cell.home(a) for a in arms}
        self.width = {a: self.open_w for a in arms}
        self.held: Held | None = None
        self.T_obj = self.scene.task.T_world_object_init.copy()
        self.phases: list[Phase] = []
        #: MotionConfig.blend: id(phase) -> (phase, context, {arm: planned path's waypoints})
        self._contexts: dict = {}
        self._paths: dict = {}  #: id(trajectory) -> (trajectory, waypoints) of planned moves
        self._grips: dict = {}  #: id(grip phase) -> the Held it starts (planner.motion.held)
        self.planners: dict[str, str] = {}
        self.blocked: dict[str, str] = {}  #: segment -> why its straight move was not free
        self.failed_segment: str | None = None  #: the free move the path search found no path for
        self.ompl_checks = 0
        #: pose -> "selection" / "motion": where each key configuration came from
        self.sources: dict[str, str] = {}
        self.fallbacks: list[dict] = []  #: where the plan deviates from the tuple, and why

    def _next_part(self) -> None:
        """The next part of a composite plan starts where this one ended: the arms, the
        grippers' openings and the phases kept, nothing held."""
        if self.held is not None:
            raise MotionError(f"a part ended with the object still held by '{self.held.arm}'")

    def _fallback(self, what: str, reason: str) -> None:
        self.fallbacks.append({"what": what, "reason": reason})

    @staticmethod
    def _other(arm: str) -> str:
        return next(a for a in ARMS if a != arm)

    @contextmanager
    def arms_at(self, q: dict | None = None):
        """Where the arms are is restored on leaving the block; q (arm -> (6,)): where to put
        them meanwhile (a configuration checked with another arm where it will be)."""
        saved = dict(self.q)
        try:
            if q:
                self.q.update(q)
            yield
        finally:
            self.q = saved

    def _context(self):
        return dict(width=dict(self.width), held=self.held, T_world_object=self.T_obj)

    def _checks(self, arm: str):
        """(free(q6) -> bool, free_many(Q (N, 6)) -> bool) for arm in the current context
        (the other arm where it is, the grippers' openings, the object held or resting)."""
        other = self._other(arm)
        q_other, ctx = self.q[other].copy(), self._context()
        if self.cfg.sphere_precheck:
            self.checker.set_state({arm: self.q[arm], other: q_other}, **ctx)
            self.pre.context()

        free = self.checker.arm_free_fn(arm, {arm: self.q[arm], other: q_other}, **ctx)

        def free_many(Q, pre: bool = True):
            """All of Q (N, 6) free, coarse to fine (every 8th sample first: a blocked path is
            usually found after a few checks). pre: the sphere pre-check first, when enabled
            (MotionConfig.sphere_precheck; a planned path's re-check goes to the exact check)."""
            Q = np.asarray(Q)
            if pre and self.cfg.sphere_precheck:
                if self.pre.rejects({arm: Q, other: q_other}).any():
                    return False
            for i in coarse_first(len(Q)):
                if not free(Q[i]):
                    self._last_bad = (i, len(Q), Q[i])
                    return False
            return True

        return free, free_many

    def _free_fn(self, arm: str):
        return self._checks(arm)[0]

    def _qpos(self):
        qpos = self.scene.model.key("home").qpos.copy()
        for a, q in self.q.items():
            qpos[self.scene.arms[a].qpos] = q
        return qpos

    # --- timing --------------------------------------------------------------------------
    def _time(self, W: np.ndarray, name: str, arm: str | None = None, tcp=False) -> Trajectory:
        """Jerk-limited timing of W; tcp: also keep the tool within the Cartesian speed."""
        try:
            v_path = self._tcp_path_speed(arm, W) if tcp else None
            return time_jerk(W, self.vmax, self.amax, self.jmax, v_path=v_path)
        except TimingError as e:
            raise MotionError(f"segment '{name}': {e}") from None

    def _tcp(self, arm: str, Q: np.ndarray) -> np.ndarray:
        from planner.kinematics import fk_np

        cell = self.scene.cell
        T = fk_np(np.atleast_2d(Q), cell.T_world_base(arm), cell.T_flange_grasp)
        return T[:, :3, 3] + gripper_geometry().tcp_z * T[:, :3, 2], T

    def _tcp_path_speed(self, arm: str, W: np.ndarray) -> float:
        """The bound on ds/dt (s: joint chord length along W) that keeps the tool at or below
        the Cartesian speed: v_tcp over the largest tool displacement per unit of s."""
        from planner.motion.paths import interpolate

        Q = interpolate(np.asarray(W, float), 0.01)
        tcp, _ = self._tcp(arm, Q)
        ds = np.linalg.norm(np.diff(Q, axis=0), axis=1)
        dx = np.linalg.norm(np.diff(tcp, axis=0), axis=1)
        ratio = float((dx / np.maximum(ds, 1e-12)).max()) if len(ds) else 0.0
        return self.v_tcp / max(ratio, 1e-9) / 1.02

    def _add_motion(self, kind: str, name: str, trajs: dict[str, Trajectory]):
        n = max(len(tr.t) for tr in trajs.values())
        t = np.arange(n) * SAMPLE_DT
        t[-1] = max(tr.duration for tr in trajs.values())
        ph = Phase(name=name, kind=kind, arms=tuple(trajs), t=t)
        if self.cfg.blend or self.cfg.held_use_max is not None:  # the context it is checked
            # in, for planner.motion.blend and .held, and the waypoints of its planned paths
            ways = {a: self._paths[id(tr)][1] for a, tr in trajs.items()
                    if self._paths.get(id(tr), (None,))[0] is tr}  # fmt: skip
            self._contexts[id(ph)] = (ph, self._context(), ways)
        for a, tr in trajs.items():
            pad = n - len(tr.t)
            ph.q[a] = np.vstack([tr.q, np.repeat(tr.q[-1:], pad, 0)])
            ph.qd[a] = np.vstack([tr.qd, np.zeros((pad, 6))])
            self.q[a] = tr.q[-1].copy()
        if len(t) > 1:
            self.phases.append(ph)

    # --- segments ------------------------------------------------------------------------
    def straight(self, arm: str, q_goal: np.ndarray, name: str, tcp=False) -> Trajectory | None:
        """The straight joint move to q_goal, timed, when every 2 ms sample is free."""
        free, free_many = self._checks(arm)
        tr = self._time(np.array([self.q[arm], q_goal]), name, arm, tcp=tcp)
        if free_many(tr.q):
            return tr
        self.blocked[name] = self._first_contact(free, tr.q)
        return None

    def _first_contact(self, free, Q) -> str:
        """What blocked the last failed dense check: a contact at its first colliding sample
        found (diagnostics)."""
        i, n, q = getattr(self, "_last_bad", (0, len(Q), Q[0]))
        free(q)
        c = self.checker.contacts()
        what = f"{c[0].kind} {c[0].geom1} / {c[0].geom2}" if c else "collision"
        return f"sample {i}/{n}: {what}"

    def move(self, arm: str, q_goal: np.ndarray, name: str) -> Trajectory:
        """A timed free move of one arm, collision-free at every 2 ms sample: the straight
        joint move when free, else a planned path (RRT-Connect, shortcut), smoothed when that stays
        free, else stopping at its corners."""
        free, free_many = self._checks(arm)
        q0 = self.q[arm]
        if not free(q0):
            raise MotionError(f"segment '{name}': start configuration is in collision")
        if not free(q_goal):
            raise MotionError(f"segment '{name}': goal configuration is in collision")
        tr = self._time(np.array([q0, q_goal]), name)
        if free_many(tr.q):
            self.planners[name] = "straight"
            return tr
        self.blocked[name] = self._first_contact(free, tr.q)
        seg_exact = sampled_segment_check(free, free_many, self.vmax, self.amax, self.jmax)
        c = self.cfg
        # first the planner's dense check at check_resolution; when the timed path then
        # touches something between those checks (a graze thinner than the resolution), the
        # search again with every segment checked at the samples its timing visits
        for exact in (False, True):
            try:
                p = plan_path(free, q0, q_goal, name, timeout_s=c.ompl_timeout_s,
                              resolution=c.check_resolution, allow_straight=False,
                              valid_many=free_many, shortcut_iters=c.shortcut_iters,
                              seg_free=seg_exact if exact else None, attempts=c.ompl_attempts,
                              check_budget=c.ompl_check_budget)  # fmt: skip
            except PathError as e:
                self.failed_segment = name
                raise MotionError(str(e)) from None
            self.ompl_checks += p.checks
            cands = []
            try:
                cands.append(("smoothed", self._time(p.waypoints, name)))
            except MotionError:
                pass
            cands.append(("corners", time_stops(p.waypoints, self.vmax, self.amax, self.jmax)))
            for how, tr in sorted(cands, key=lambda c: c[1].duration):
                if free_many(tr.q, pre=how == "smoothed"):  # the timed path, every sample
                    checked = ", segments checked at their samples" if exact else ""
                    self.planners[name] = (
                        f"{p.planner}, {len(p.waypoints)} waypoints, {how}{checked}"
                    )
                    if self.cfg.blend:  # its waypoints, for planner.motion.blend
                        self._paths[id(tr)] = (tr, np.asarray(p.waypoints, float))
                    return tr
        raise MotionError(f"segment '{name}': timed path grazes an obstacle between checks")

    def _line_dev(self, arm: str, Q: np.ndarray, T0, T1) -> float:
        """[m] how far the tool of the joint path Q leaves the straight line T0 -> T1
        (position; orientation counted at 10 cm per rad)."""
        _, T = self._tcp(arm, Q)
        p, a, b = T[:, :3, 3], T0[:3, 3], T1[:3, 3]
        ab = b - a
        lam = np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0, 1)
        dpos = np.linalg.norm(p - (a + lam[:, None] * ab), axis=1)
        Rs = line_poses(T0, T1, step=max(np.linalg.norm(ab) / (len(Q) - 1), 1e-4))
        if len(Rs) != len(Q):
            Rs = [
                Rs[min(len(Rs) - 1, int(round(i * (len(Rs) - 1) / (len(Q) - 1))))]
                for i in range(len(Q))
            ]
        drot = np.array([np.arccos(np.clip((np.trace(R[:3, :3].T @ Ti[:3, :3]) - 1) / 2, -1, 1))
                         for R, Ti in zip(Rs, T, strict=True)])  # fmt: skip
        return float(np.max(dpos + 0.1 * drot))

    def cartesian(self, arm: str, T0, T1, kind: str, name: str, q_end=None, line=True):
        """A short move of the tool from T0 to T1 (approach, lift, retreat). line: the tool
        must stay within line_tolerance of the straight line; else any free joint path.
        Tried first: the straight joint move to q_end (default: the IK branch at T1 nearest
        where the arm is); else the line tracked with mink."""
        free, free_many = self._checks(arm)
        if q_end is None:
            try:
                q_end = self.key_config(arm, T1, name)
            except MotionError:
                q_end = None
        else:  # the same pose, each joint's turn nearest where the arm is
            q_end = nearest_turn(q_end, self.q[arm])
        if q_end is not None:
            Q = np.linspace(self.q[arm], q_end, 21)
            if not line or self._line_dev(arm, Q, T0, T1) <= self.cfg.line_tolerance:
                tr = self._time(np.array([self.q[arm], q_end]), name, arm, tcp=True)
                if free_many(tr.q):
                    self.planners[name] = "joint"
                    self._add_motion(kind, name, {arm: tr})
                    return
        try:
            W = track_line(self.refiners[arm], self._qpos(), self.q[arm], T0, T1, name)
        except CartesianError as e:
            if line and q_end is not None and self._near_line(arm, kind, name, e, q_end, T0, T1):
                return
            raise MotionError(str(e)) from None
        tr = self._time(W, name, arm, tcp=True)
        if not free_many(tr.q):
            bad = next(q for q in tr.q if not free(q))
            free(bad)
            c = self.checker.contacts()[0]
            raise MotionError(
                f"segment '{name}': straight move collides ({c.kind}: {c.geom1} / {c.geom2}, "
                f"{-c.dist * 1000:.1f} mm)"
            )
        self.planners[name] = "line"
        self._add_motion(kind, name, {arm: tr})

    def _near_line(self, arm, kind, name, err, q_end, T0, T1) -> bool:
        """When the line cannot be tracked (a wrist singularity on it): a joint-space
        approach to q_end within `singular_line_tolerance` of the line, collision-free at
        every 2 ms sample: the straight joint move, or the tracked part of the line then
        the straight joint move from where tracking stopped, whichever stays nearer the
        line (measured on the timed samples). Adds it and returns True, else False."""
        _, free_many = self._checks(arm)
        q0 = self.q[arm]
        paths = [np.array([q0, q_end])]
        if err.partial is not None and len(err.partial) > 1:
            paths.append(np.vstack([err.partial, q_end[None]]))
        best = None
        for W in paths:
            try:
                tr = self._time(W, name, arm, tcp=True)
            except MotionError:
                continue
            dev = self._line_dev(arm, tr.q[:: max(1, len(tr.q) // 60)], T0, T1)
            if best is None or dev < best[0]:
                best = (dev, tr, len(W))
        if best is None or best[0] > self.cfg.singular_line_tolerance:
            return False
        dev, tr, n = best
        if not free_many(tr.q):
            return False
        how = "joint" if n == 2 else "line, then joint"
        self.planners[name] = f"{how} ({dev * 1000:.1f} mm off the line: {err})"
        self._add_motion(kind, name, {arm: tr})
        return True

    def key_config(
        self, arm: str, T: np.ndarray, name: str, q_ref=None, q_given=None, exclude=()
    ) -> np.ndarray:
        """arm's configuration at T, collision-free in the current context: the given one
        (chosen by the selection filter) refined on the model, else the IK branch nearest
        q_ref (default: where the arm is now) and not near one in `exclude`."""
        q_ref = self.q[arm] if q_ref is None else q_ref
        try:
            kc = solve_key_config(self.scene, arm, T, q_ref, self._free_fn(arm),
                                  self.refiners[arm], self._qpos(), q_given,
                                  exclude)  # fmt: skip
        except KeyConfigError as e:
            raise MotionError(f"key pose '{name}': {e}") from None
        # the turn of each joint nearest where the arm is (the IK and the filter give the
        # value nearest home: after a wrist has turned, the next key pose would otherwise
        # be reached by turning it back a whole turn, through whatever is in the way)
        return nearest_turn(kc.q, self.q[arm])

    def _update_object(self) -> None:
        """Where the object is now (it moves with the gripper that holds it)."""
        self.checker.set_state(dict(self.q), **self._context())
        self.T_obj = self.checker.T_world_object.copy()

    def grip(self, arm: str, T_world_grasp: np.ndarray, name: str, stage: str):
        """arm closes on the object at T_world_grasp: held where the gripper closed on it,
        or where the tuple says physics leaves it (ChosenTuple.settled[stage]; the object
        then moves to that pose in the hand, as it does when the pads close)."""
        self._update_object()
        chosen = getattr(self, "chosen", None)
        settled = None if chosen is None else chosen.settled.get(stage)
        if settled is None:
            T_go = np.linalg.inv(T_world_grasp) @ self.T_obj
        else:
            T_go = np.asarray(settled, float)
            self.T_obj = T_world_grasp @ T_go
        self.width[arm] = held_width(T_go, self.P_object)
        self.held = Held(arm, T_go)
        ph = Phase(name=name, kind="grip", arms=(arm,), width=self.width[arm],
                   force=self.grip_force, stage=stage,
                   T_grasp_object=None if settled is None else T_go.copy())  # fmt: skip
        self._grips[id(ph)] = self.held
        self.phases.append(ph)

    def _release_width(self, arm: str) -> float:
        """Open just past the held width: enough to let go, clear of the other gripper; when
        that opening touches something (the other gripper after the handover, a bin wall
        after the place), the widest of a few narrower ones (down to 2 mm past the held
        width) that is free.
        """
        widths = release_widths(self.width[arm], self.cfg, self.open_w)
        held = self.held if self.held is None or self.held.arm != arm else None
        for w in widths:
            ctx = self._context() | {"held": held, "width": dict(self.width) | {arm: w}}
            self.checker.set_state(dict(self.q), **ctx)
            if not self.checker.collides():
                return w
        return widths[0]

    def release(self, arm: str, name: str, width: float | None = None, stage: str = "open"):
        self._update_object()
        if self.held is not None and self.held.arm == arm:
            self.held = None
        w = self._release_width(arm) if width is None else float(width)
        self.width[arm] = w
        self.phases.append(Phase(name=name, kind="release", arms=(arm,), width=w, stage=stage))

    def handover_release(self, arm_from: str, arm_to: str, T_to: np.ndarray, name: str):
        """arm_to grips the object where it is; arm_from lets go."""
        self.grip(arm_to, T_to, f"{arm_to} grip (regrasp)", stage="regrasp")
        w = self._release_width(arm_from)
        self.width[arm_from] = w
        self.phases.append(
            Phase(name=name, kind="release", arms=(arm_from,), width=w, stage="handover")
        )

    def parallel(self, first: tuple, second: tuple, name: str) -> None:
        """Two moves (arm, q_goal or a timed Trajectory, name) of different arms, together
        when collision-free, else one after the other (straight moves in either order, then
        planned ones)."""
        (a1, g1, n1), (a2, g2, n2) = first, second
        if self.cfg.parallel:  # both straight and free together: the moves that run
            s1 = g1 if isinstance(g1, Trajectory) else self._time(np.array([self.q[a1], g1]), n1)
            s2 = g2 if isinstance(g2, Trajectory) else self._time(np.array([self.q[a2], g2]), n2)
            if self._together_free(a1, s1, a2, s2):
                self._mark_straight(first, second)
                self._add_motion("move", name, {a1: s1, a2: s2})
                return
        # one after the other, both straight: either order (each checked with the other arm
        # where it is during that move); with cfg.stagger both orders, the second move
        # started part way into the first where that is free (the shortest such phase)
        turns = []
        for x, y in ((first, second), (second, first)):
            both = self._straight_in_turn(x, y)
            if both is not None:
                self._mark_straight(x, y)
                turns.append(((x[0], both[0], x[2]), (y[0], both[1], y[2])))
                if not self.cfg.stagger:
                    break
        if turns:
            self._in_turn(turns, name)
            return
        with self.arms_at():
            tr1 = g1 if isinstance(g1, Trajectory) else self.move(a1, g1, n1)
            self.q[a1] = tr1.q[-1].copy()
            tr2 = g2 if isinstance(g2, Trajectory) else self.move(a2, g2, n2)
        if self.cfg.parallel and self._together_free(a1, tr1, a2, tr2):
            self._add_motion("move", name, {a1: tr1, a2: tr2})
        else:
            self._in_turn([((a1, tr1, n1), (a2, tr2, n2))], name)

    def _in_turn(self, turns: list, name: str) -> None:
        """Two moves one after the other, each free with the other arm where it is then:
        turns, [((arm, trajectory, name) first, (...) second)] in either order. With
        cfg.stagger (and cfg.parallel) the shortest phase in which the second starts
        STAGGER_SHARES of the way into the first and every 2 ms sample of the two together
        is free; else the first entry as two phases."""
        best = None
        if self.cfg.stagger and self.cfg.parallel:
            for (a1, tr1, n1), (a2, tr2, n2) in turns:
                for share in STAGGER_SHARES:
                    k = int(round(share * (len(tr1.t) - 1)))
                    T = max(tr1.duration, k * SAMPLE_DT + tr2.duration)
                    if best is not None and T >= best[0]:
                        break  # later shares only lengthen it
                    late = delayed(tr2, k)
                    if self._together_free(a1, tr1, a2, late):
                        note = (f"{n2} starts {k * SAMPLE_DT:.2f} s into {n1} "
                                f"({tr1.duration + tr2.duration:.2f} -> {T:.2f} s)")  # fmt: skip
                        best = (T, {a1: tr1, a2: late}, note)
                        break
        if best is not None:
            self.planners[f"stagger: {name}"] = best[2]
            self._add_motion("move", name, best[1])
            return
        (a1, tr1, n1), (a2, tr2, n2) = turns[0]
        self._add_motion("move", n1, {a1: tr1})
        self._add_motion("move", n2, {a2: tr2})

    def _mark_straight(self, *moves) -> None:
        for _, g, n in moves:
            if not isinstance(g, Trajectory):
                self.planners[n] = "straight"

    def _straight_or_checked(self, arm: str, goal, name: str) -> Trajectory | None:
        """The straight move to goal (a configuration), or goal itself (a Trajectory timed in
        another context) when it starts where the arm is and is free here; else None."""
        if not isinstance(goal, Trajectory):
            return self.straight(arm, goal, name)
        if not np.allclose(goal.q[0], self.q[arm]):
            return None
        return goal if self._checks(arm)[1](goal.q) else None

    def _straight_in_turn(self, x: tuple, y: tuple) -> tuple | None:
        """x's straight move, then y's from where x ended: (trajectory x, trajectory y) when
        both are free, else None (the arms' state unchanged)."""
        (ax, gx, nx), (ay, gy, ny) = x, y
        with self.arms_at():
            if isinstance(gx, Trajectory):  # timed before in another context: check it here
                trx = gx if self._checks(ax)[1](gx.q) else None
            else:
                trx = self.straight(ax, gx, nx)
            if trx is None:
                return None
            self.q[ax] = trx.q[-1].copy()
            try_y = self._straight_or_checked(ay, gy, ny)
        return None if try_y is None else (trx, try_y)

    def _together_free(self, a1, tr1, a2, tr2) -> bool:
        n = max(len(tr1.t), len(tr2.t))
        idx = np.arange(n)
        Q1 = tr1.q[np.minimum(idx, len(tr1.t) - 1)]
        Q2 = tr2.q[np.minimum(idx, len(tr2.t) - 1)]
        ctx = self._context()
        if self.cfg.sphere_precheck:
            self.checker.set_state({a1: Q1[0], a2: Q2[0]}, **ctx)
            self.pre.context()
        if self.cfg.sphere_precheck and self.pre.rejects({a1: Q1, a2: Q2}).any():
            return False
        free = self.checker.arm_free_fn((a1, a2), {a1: Q1[0], a2: Q2[0]}, **ctx)
        return all(free(Q1[i], Q2[i]) for i in coarse_first(n))
