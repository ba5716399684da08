"""The full bimanual sequence: pick -> handover -> regrasp -> place, as a timed Plan.

Holding arm H (default left) and receiving arm R (default right):

    H: home -> pre-pick -> pick (approach) -> grip -> handover pose (direct, else via lift)
    R: home -> pre-regrasp -> regrasp (approach) -> grip;  H: release -> retreat -> home
    R: -> place (direct, else via pre-place and approach) -> release -> retreat -> home

Free moves are straight joint moves when every 2 ms sample of the timed move is
collision-free, else OMPL RRTConnect, shortcut, then smoothed (a spline through the shortcut
waypoints) or stopping at its corners, whichever is faster and collision-free at every 2 ms
sample. Approaches onto a grasp or place are joint-space moves when the tool stays within
`line_tolerance` of the straight line, else the line tracked with mink; lifts and retreats
need no line. Every segment is timed jerk-limited (ruckig) at the UR12e's limits. Two moves
of different arms run at the same time when the combined motion is collision-free at every
sample. Dense checks run a batched sphere pre-check before the exact MuJoCo check.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from planner.motion.cartesian import CartesianError, line_poses, track_line
from planner.motion.collision import CellChecker, Held, SpherePrecheck
from planner.motion.keyconfig import IKRefiner, KeyConfigError, nearest_turn, solve_key_config
from planner.motion.paths import PathError, plan_path
from planner.motion.timing import TimingError, Trajectory, dedupe, time_jerk, time_stops
from planner.plan import Phase
from twin.cell import ARMS, UR12E_VMAX
from twin.gripper import gripper_geometry
from twin.scene import Scene

KEYS = ("pk", "ho", "rg", "pl")


class MotionError(RuntimeError):
    """Motion generation failed; str() names the segment and the reason."""


@dataclass(frozen=True)
class KeyPoses:
    pk: np.ndarray  #: (4, 4) T_world_grasp, holding arm picks
    ho: np.ndarray  #: (4, 4) holding arm at the handover
    rg: np.ndarray  #: (4, 4) receiving arm regrasps
    pl: np.ndarray  #: (4, 4) receiving arm places

    def as_dict(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in KEYS}


#: [rad] shoulder-pan turns of the holding arm, from home, tried (in the order that takes
#: its tool farthest from the other arm's base) when the receiving arm finds no way home past
#: it after the place (SequencePlanner._way_home)
ASIDE_PAN = (0.8, -0.8, 1.6, -1.6)


@dataclass
class MotionConfig:
    pregrasp_offset: float = 0.10  #: [m] back along the grasp z before pick/regrasp/place
    lift_height: float = 0.15  #: [m] straight up after the pick
    retreat_offset: float = 0.10  #: [m] back along the grasp z after a release
    open_width: float | None = None  #: [m] opening before grasps (None: full stroke)
    release_clearance: float = 0.02  #: [m] a release opens to the held width plus this
    pregrasp_clearance: float = 0.03  #: [m] before a grasp the gripper opens to its width + this
    place_clearance: float = 0.004  #: [m] the place approach stops this high above the target
    speed_scale: float | None = None  #: fraction of the planner's full speed (None: cell)
    accel_limits: np.ndarray | None = None  #: (6,) [rad/s^2] (None: cell)
    jerk_limits: np.ndarray | None = None  #: (6,) [rad/s^3] (None: cell)
    cartesian_speed: float | None = None  #: [m/s] TCP speed on approach/lift/retreat (None: cell)
    #: OMPL's work per query in validity checks (not seconds: the result does not depend on
    #: the machine's load), the queries per free segment (RRTConnect near the straight line
    #: twice, over the joint range, BKPIECE1) and a wall-clock safety net per segment
    ompl_check_budget: int = 20000
    ompl_attempts: int = 4
    ompl_timeout_s: float = 10.0  #: [s]
    check_resolution: float = 0.01  #: [rad] dense check of planner segments and shortcuts
    parallel: bool = True  #: let both arms move together where that is collision-free
    line_tolerance: float = 0.005  #: [m] an approach may leave its straight line by this
    #: [m] ... and by this where the line cannot be tracked (a wrist singularity on it)
    singular_line_tolerance: float = 0.010
    direct: bool = True  #: pick -> handover and regrasp -> place as one free move when free
    lift_heights: tuple = (0.03, 0.06)  #: [m] shorter lifts tried before lift_height
    #: [m] when no lift is free (a ceiling or shelf over the object) the pick is extracted
    #: the way the gripper came in: raised this much off its support and backed off along
    #: the approach by pregrasp_offset (pre_poses()["extract"]), then planned to HO
    extract_lift: float = 0.01
    shortcut_iters: int = 40  #: random shortcuts after the greedy pass on planner paths
    #: other RG branches (nearest home first) tried when OMPL finds no way from home to the
    #: pre-regrasp of the chosen one (a pocket behind the table edge, say)
    regrasp_alternatives: int = 2
    #: the batched sphere pre-check in front of the exact check on dense checks; off by
    #: default: on this cell's queries it rejected no state the exact check had to (what
    #: blocks paths here is held-object, finger and within-clearance contact), so it only
    #: added time (make motion-bench measures it)
    sphere_precheck: bool = False


@dataclass
class MotionResult:
    phases: list[Phase]
    key_configs: dict[str, dict[str, np.ndarray]]
    q_start: dict[str, np.ndarray]
    planners: dict[str, str] = field(default_factory=dict)  #: segment -> straight/rrtconnect
    time_s: float = 0.0
    roles: tuple[str, str] = ("left", "right")  #: (holding, receiving)
    checks: dict = field(default_factory=dict)  #: exact / sphere-checked / rejected counts
    blocked: dict = field(default_factory=dict)  #: segment -> what blocked its straight move


def coarse_first(n: int, stride: int = 8) -> np.ndarray:
    """0..n-1 with every stride-th index first: a blocked path is usually found early."""
    coarse = np.arange(0, n, stride)
    return np.concatenate([coarse, np.setdiff1d(np.arange(n), coarse)])


def held_width(T_grasp_object: np.ndarray, P_object: np.ndarray) -> float:
    """Pad opening [m] when closed on the object: the widest object point between the pads."""
    g = gripper_geometry()
    P = P_object @ T_grasp_object[:3, :3].T + T_grasp_object[:3, 3]
    hy, hz = g.pad_half_size[1], g.pad_half_size[2]
    inside = (np.abs(P[:, 1]) <= hy) & (np.abs(P[:, 2] - g.pad_center_z) <= hz)
    if not inside.any():
        return 0.0
    return float(min(g.stroke, 2 * np.abs(P[inside, 0]).max()))


def pregrasp_width(held_w: float, cfg: MotionConfig, stroke: float | None = None) -> float:
    """[m] the opening before a grasp whose held width is held_w: the motion opens to it
    before the pick and the regrasp; the selection filter checks the pre-poses with it."""
    stroke = gripper_geometry().stroke if stroke is None else stroke
    return float(min(stroke, held_w + cfg.pregrasp_clearance))


def release_widths(held_w: float, cfg: MotionConfig, stroke: float | None = None) -> list:
    """[m] the openings a release tries, widest first: held width + release_clearance, then
    narrower ones down to 2 mm past the held width (clear of the other gripper at the
    handover, of a bin wall at the place). The motion opens to the first that is free; the
    selection filter checks the same list."""
    stroke = gripper_geometry().stroke if stroke is None else stroke
    extra = (cfg.release_clearance, 0.015, 0.01, 0.007, 0.004, 0.002)
    return [float(min(stroke, held_w + e)) for e in extra]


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


def _offset(T: np.ndarray, back: float = 0.0, up: float = 0.0) -> np.ndarray:
    """T moved `back` [m] against its approach axis (-z) and `up` [m] along world z; works on
    one (4, 4) pose or a batch (..., 4, 4)."""
    out = np.array(T, dtype=float, copy=True)
    out[..., :3, 3] = out[..., :3, 3] - back * out[..., :3, 2]
    out[..., 2, 3] += up
    return out


def pre_poses(key: KeyPoses | dict, cfg: MotionConfig) -> dict[str, np.ndarray]:
    """The intermediate poses the sequence visits besides the four key poses, from one
    MotionConfig: the selection filter checks them and the motion plans through them, so both
    use this function. Works on single poses (4, 4) or batches (N, 4, 4).

    prepick / prerg: the grasp backed off along its approach; lift: the pick raised;
    extract: the pick backed off along its approach, just off its support; short_lifts: the
    pick raised by each of lift_heights (a list, highest first);
    ho_retreat: the holding gripper backed off after the handover; place: the place pose
    `place_clearance` above the target; preplace: from above, straight above it, from the
    side (a shelf), backed off along the approach just above the support.
    """
    k = key.as_dict() if isinstance(key, KeyPoses) else key
    pl = np.asarray(k["pl"], float)
    from_above = pl[..., 2, 2] < -0.5
    side = _offset(pl, back=cfg.pregrasp_offset, up=cfg.place_clearance)
    above = _offset(pl, up=cfg.pregrasp_offset)
    preplace = np.where(from_above[..., None, None], above, side)
    place = _offset(pl, up=cfg.place_clearance)
    return {
        "prepick": _offset(k["pk"], back=cfg.pregrasp_offset),
        "lift": _offset(k["pk"], up=cfg.lift_height),
        "extract": _offset(k["pk"], back=cfg.pregrasp_offset, up=cfg.extract_lift),
        # the shorter lifts, highest first: a list of poses (or batches)
        "short_lifts": [_offset(k["pk"], up=h) for h in sorted(cfg.lift_heights, reverse=True)],
        "prerg": _offset(k["rg"], back=cfg.pregrasp_offset),
        # halfway along the regrasp approach (the filter checks the line between the ends)
        "prerg_mid": _offset(k["rg"], back=cfg.pregrasp_offset / 2),
        "ho_retreat": _offset(k["ho"], back=cfg.retreat_offset),
        "place": place,
        "preplace": preplace,
        "pl_retreat": _offset(place, back=cfg.retreat_offset),
    }


class SequencePlanner:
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
        self.q = {a: cell.home(a) for a in (self.H, self.R)}
        self.width = {self.H: self.open_w, self.R: self.open_w}
        self.held: Held | None = None
        self.T_obj = self.scene.task.T_world_object_init.copy()
        self.phases: list[Phase] = []
        self.planners: dict[str, str] = {}
        self.blocked: dict[str, str] = {}  #: segment -> why its straight move was not free
        self.failed_segment: str | None = None  #: the free move OMPL found no path for
        self.ompl_checks = 0

    def _context(self):
        return dict(width=dict(self.width), held=self.held, T_world_object=self.T_obj)

    def _checks(self, arm: str):
        """(free(q6) -> bool, free_many(Q (N, 6)) -> bool) for arm in the current context
        (the other arm where it is, the grippers' openings, the object held or resting)."""
        other = self.R if arm == self.H else self.H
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
        t = np.arange(n) * 0.002
        t[-1] = max(tr.duration for tr in trajs.values())
        ph = Phase(name=name, kind=kind, arms=tuple(trajs), t=t)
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
        joint move when free, else a planned path (OMPL, shortcut), smoothed when that stays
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

    def _short_lift(self, arm: str, T_pk: np.ndarray, q_ho: np.ndarray, heights) -> tuple | None:
        """Lift by the first of `heights` [m] from which the straight joint move to q_ho is
        free (the lift itself a free joint move within the tool speed); adds the lift and
        returns the timed move to HO for parallel(), or None (nothing added)."""
        q0 = self.q[arm].copy()
        for h in heights:
            T_up = _offset(T_pk, up=h)
            try:
                q_up = self.key_config(arm, T_up, f"lift {h * 100:.0f} cm")
            except MotionError:
                continue
            up = self.straight(arm, q_up, f"{arm} lift", tcp=True)
            if up is None:
                continue
            self.q[arm] = q_up
            to_ho = self.straight(arm, q_ho, f"{arm} lift -> handover")
            self.q[arm] = q0
            if to_ho is not None:
                self.planners[f"{arm} lift"] = f"joint, {h * 100:.0f} cm"
                self._add_motion("lift", f"{arm} lift", {arm: up})
                self.planners[f"{arm} lift -> handover"] = "straight"
                return (arm, to_ho, f"{arm} lift -> handover")
        return None

    def _lift_or_extract(self, arm: str, T_pk, pp: dict, q_ho) -> tuple:
        """The full lift; when it collides (a ceiling, a shelf over the object), the first
        free of: the pick extracted back along its approach (pre_poses()["extract"]), the
        shorter lifts; each followed by a planned move to q_ho (parallel())."""
        name = f"{arm} lift"
        tries = [("lift", pp["lift"], False, f"{arm} lift -> handover")]
        tries.append(("extract", pp["extract"], False, f"{arm} extract -> handover"))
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
        self._update_object()
        T_go = np.linalg.inv(T_world_grasp) @ self.T_obj
        self.width[arm] = held_width(T_go, self.P_object)
        self.held = Held(arm, T_go)
        self.phases.append(
            Phase(
                name=name,
                kind="grip",
                arms=(arm,),
                width=self.width[arm],
                force=self.grip_force,
                stage=stage,
            )  # fmt: skip
        )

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
        when collision-free."""
        (a1, g1, n1), (a2, g2, n2) = first, second
        q_before = dict(self.q)
        if self.cfg.parallel:  # both straight and free together: the moves that run
            s1 = g1 if isinstance(g1, Trajectory) else self._time(np.array([self.q[a1], g1]), n1)
            s2 = g2 if isinstance(g2, Trajectory) else self._time(np.array([self.q[a2], g2]), n2)
            if self._together_free(a1, s1, a2, s2):
                for g, n in ((g1, n1), (g2, n2)):
                    if not isinstance(g, Trajectory):
                        self.planners[n] = "straight"
                self._add_motion("move", name, {a1: s1, a2: s2})
                return
        # one after the other, both straight: either order (each checked with the other arm
        # where it is during that move)
        for (x, gx, nx), (y, gy, ny) in ((first, second), (second, first)):
            if isinstance(gx, Trajectory):  # timed before in another context: check it here
                trx = gx if self._checks(x)[1](gx.q) else None
            else:
                trx = self.straight(x, gx, nx)
            if trx is None:
                continue
            self.q[x] = trx.q[-1].copy()
            try:
                goal_y = self.q[y] if isinstance(gy, Trajectory) else gy
                if isinstance(gy, Trajectory) and not np.allclose(gy.q[0], self.q[y]):
                    goal_y = None
                try_y = None if goal_y is None else (
                    gy if isinstance(gy, Trajectory) and self._checks(y)[1](gy.q)
                    else None if isinstance(gy, Trajectory) else self.straight(y, gy, ny)
                )  # fmt: skip
            finally:
                self.q = dict(q_before)
            if try_y is not None:
                for g, n in ((gx, nx), (gy, ny)):
                    if not isinstance(g, Trajectory):
                        self.planners[n] = "straight"
                self._add_motion("move", nx, {x: trx})
                self._add_motion("move", ny, {y: try_y})
                return
        tr1 = g1 if isinstance(g1, Trajectory) else self.move(a1, g1, n1)
        self.q[a1] = tr1.q[-1].copy()
        tr2 = g2 if isinstance(g2, Trajectory) else self.move(a2, g2, n2)
        self.q = dict(q_before)
        if self.cfg.parallel and self._together_free(a1, tr1, a2, tr2):
            self._add_motion("move", name, {a1: tr1, a2: tr2})
        else:
            self._add_motion("move", n1, {a1: tr1})
            self._add_motion("move", n2, {a2: tr2})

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
            self.planners["R home"] += f" ({H} aside, pan {q_aside[0] - home(H)[0]:+.1f} rad)"
            self.failed_segment = None  # recovered, as the regrasp fallback records it
            return
        raise first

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
    def plan(
        self, key: KeyPoses, q_key: dict | None = None, roles: tuple[str, str] | None = None
    ) -> MotionResult:
        """The timed sequence through the key poses.

        roles: (holding, receiving) arms for this tuple (default: the cell config's roles).

        q_key: key configurations already chosen by the selection filter, key -> (6,) for
        the arm of that key ("pk", "ho" holding; "prerg", "rg", "pl" receiving; any subset).
        They are planned from as given (refined on the model, same branch); the pre-poses
        take the IK branch nearest their key configuration.
        """
        t0 = time.perf_counter()
        st0 = dict(self.checker.stats) | {f"sphere_{k}": v for k, v in self.pre.stats.items()}
        cell = self.scene.cell
        self.H, self.R = roles or (cell.holding_arm, cell.receiving_arm)
        self._reset_state()
        H, R, c = self.H, self.R, self.cfg
        qk = {k: np.asarray(v, float) for k, v in (q_key or {}).items()}
        q_start = {a: q.copy() for a, q in self.q.items()}
        pp = pre_poses(key, c)
        keys: dict[str, dict[str, np.ndarray]] = {}
        # open each gripper just enough for its grasp (clear of neighbours in a bin or shelf)
        T_init, T_target = (
            self.scene.task.T_world_object_init,
            self.scene.task.T_world_object_target,
        )
        for arm, T_g, T_o, what in ((H, key.pk, T_init, "pick"), (R, key.pl, T_target, "regrasp")):
            w = held_width(np.linalg.inv(T_g) @ T_o, self.P_object)
            self.release(arm, f"{arm} open for {what}", pregrasp_width(w, c, self.open_w))
        # pick
        q_pk = self.key_config(H, key.pk, "pk", q_given=qk.get("pk"))
        keys["pk"] = {H: q_pk}
        q_prepick = self.key_config(H, pp["prepick"], "pre-pick", q_ref=q_pk)
        self._add_motion("move", f"{H} home -> pre-pick", {H: self.move(H, q_prepick, "pre-pick")})
        self.cartesian(H, pp["prepick"], key.pk, "approach", f"{H} approach pick", q_end=q_pk)
        self.grip(H, key.pk, f"{H} grip (pick)", stage="pick")
        keys["pk"] = {H: self.q[H].copy()}  # where the arm is (the turns it took there)
        # handover: H to HO (directly when free, else via the lift) while R goes to pre-regrasp
        q_save = dict(self.q)
        q_ho = self.key_config(H, key.ho, "ho", q_given=qk.get("ho"))
        self.q[H] = q_ho
        q_rg = self.key_config(R, key.rg, "rg", q_given=qk.get("rg"))
        q_prerg = self.key_config(R, pp["prerg"], "pre-regrasp", q_ref=q_rg,
                                  q_given=qk.get("prerg"))  # fmt: skip
        self.q = dict(q_save)
        keys["ho"] = {H: q_ho}
        tried, err = [], None
        for alt in range(1 + c.regrasp_alternatives):
            if alt:  # the pre-regrasp was out of OMPL's reach: the next RG branch from home
                self.q[H] = q_ho
                try:
                    q_rg = self.key_config(R, key.rg, "rg", q_ref=self.scene.cell.home(R),
                                           exclude=tried)  # fmt: skip
                    q_prerg = self.key_config(R, pp["prerg"], "pre-regrasp", q_ref=q_rg)
                except MotionError:
                    raise err from None
                finally:
                    self.q = dict(q_save)
            tried.append(q_rg)
            keys["rg"] = {R: q_rg}
            keys["prerg"] = {R: q_prerg}
            mark = (len(self.phases), dict(self.planners), dict(self.q))
            try:
                self._to_handover(key, q_ho, q_prerg, pp)
                if alt:
                    self.planners[f"{R} regrasp branch"] = f"alternative {alt} (from home)"
                break
            except MotionError as e:
                if self.failed_segment != f"{R} home -> pre-regrasp":
                    raise
                err, self.failed_segment = e, None
                del self.phases[mark[0] :]
                self.planners, self.q = mark[1], dict(mark[2])
        else:
            raise err
        self.cartesian(R, pp["prerg"], key.rg, "approach", f"{R} approach regrasp", q_end=q_rg)
        self.handover_release(H, R, key.rg, f"{H} release (handover)")
        keys["ho"], keys["rg"] = {H: self.q[H].copy()}, {R: self.q[R].copy()}
        self.retreat(H, key.ho, pp["ho_retreat"], f"{H} retreat")
        # place: H home while R to the place (directly when free, else via pre-place), on the
        # branch of the chosen place configuration
        q_place = None
        q_h = self.q[H]
        self.q[H] = self.scene.cell.home(H)  # the place is chosen, as the filter checks it,
        if c.direct:  # with H at home (where it will be): at its retreat pose it can block
            try:  # the filter's branch
                q_place = self.key_config(R, pp["place"], "place", q_ref=qk.get("pl"))
            except MotionError:
                q_place = None
        self.q[H] = q_h
        to_pl = None
        if q_place is not None:  # checked with H at home: H goes there first if not together
            q_h = self.q[H]
            self.q[H] = self.scene.cell.home(H)
            to_pl = self.straight(R, q_place, f"{R} regrasp -> place")
            self.q[H] = q_h
        if to_pl is not None:
            self.planners[f"{R} regrasp -> place"] = "straight (direct)"
            self.parallel(
                (H, self.scene.cell.home(H), f"{H} -> home"),
                (R, to_pl, f"{R} regrasp -> place"),
                f"{H} home, {R} to place",
            )
        else:
            q_h = self.q[H]
            self.q[H] = self.scene.cell.home(H)
            try:
                q_prepl = self.key_config(R, pp["preplace"], "pre-place", q_ref=qk.get("pl"))
            except MotionError:
                if q_place is None:
                    self.q[H] = q_h
                    raise
                q_prepl = None  # no free pre-place: a planned move to the place itself
            self.q[H] = q_h
            if q_prepl is not None:
                self.parallel(
                    (H, self.scene.cell.home(H), f"{H} -> home"),
                    (R, q_prepl, f"{R} regrasp -> pre-place"),
                    f"{H} home, {R} to pre-place",
                )
                self.cartesian(R, pp["preplace"], pp["place"], "approach", f"{R} approach place",
                               q_end=q_place)  # fmt: skip
            else:
                self.parallel(
                    (H, self.scene.cell.home(H), f"{H} -> home"),
                    (R, q_place, f"{R} regrasp -> place"),
                    f"{H} home, {R} to place",
                )
        keys["pl"] = {R: self.q[R].copy()}
        self.release(R, f"{R} release (place)", stage="place")
        self.retreat(R, pp["place"], pp["pl_retreat"], f"{R} retreat")
        self._way_home(H, R)
        st1 = dict(self.checker.stats) | {f"sphere_{k}": v for k, v in self.pre.stats.items()}
        checks = {k: st1[k] - st0.get(k, 0) for k in st1}
        return MotionResult(
            self.phases, keys, q_start, self.planners, time.perf_counter() - t0, (H, R), checks,
            dict(self.blocked),
        )  # fmt: skip
