"""Stream a plan to the robot side (twin or bridges) and watch it execute.

`execute(plan, link, cfg)`:
1. waits for every arm's liveliness and state and reads its info (realtime or lockstep);
2. refuses to start when the measured q differs from the plan's start by more than
   `cfg.start_tol` [rad];
3. streams one setpoint per arm every 2 ms: realtime on a drift-free monotonic schedule,
   lockstep as fast as the twin applies them (at most `cfg.window` setpoints ahead);
   arms a phase does not name hold their last setpoint;
4. runs gripper phases: sends the command, keeps streaming hold setpoints, waits until the
   gripper reports done (and, for a grip, an object held);
5. aborts on a vanished robot, a state older than `cfg.stale_s` (realtime, after a stall of
   this process's own loop or its realtime set-up: judged once the receive path had
   RECEIVE_GRACE_S to deliver what arrived meanwhile), a robot fault, a tracking error over
   `cfg.track_err_max`, a dropped object or a gripper timeout, and then sends a final hold
   setpoint (the robots also hold when the executor's token goes).

Realtime, the 500 Hz loop does only what cannot wait (docs/realtime.md): it waits with
link.robot_side.Pacer (sleep, then spin to the deadline), checks, sends and hands one row to
the recorder (a copy into preallocated buffers; the Rerun work runs in the recorder's own
thread). The garbage collector is frozen after set-up and disabled while streaming (young
collections between phases only), the interpreter's thread switch interval is short, and
the process runs with SCHED_FIFO / a lower nice value where the system permits
(`cfg.rt_priority`; one line says what it got). Per period it records the send lateness,
the worst state age and the worst tracking error (Result.lateness_s, state_age_s,
track_err_rad).
"""

from __future__ import annotations

import gc
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from executor.link import RobotLink
from link import protocol as P
from link.robot_side import Pacer, RealtimeMode
from planner.plan import Plan

DT = P.PERIOD_S
RING = 1024  #: setpoints kept per arm for the tracking check (2 s; a state is never older)
#: [s] realtime: after the stream's own loop woke more than STALL_S late (this process was
#: descheduled: a busy or virtualised machine), a state that looks older than the limit is
#: judged only once the receive path had up to RECEIVE_GRACE_S to deliver what arrived
#: meanwhile. The states queued behind the stall are not old; without the grace a 60 ms stall
#: of the executor itself read as "state of 'left' is 65 ms old" while the twin was fine.
#: The same holds for the first check after the realtime set-up (`RealtimeMode.enter`: a
#: full collection that held the GIL; before this, 2 of 3 realtime `make sim` runs on a busy
#: host aborted at once with "state of 'right' is 214-366 ms old").
#: A robot that really went silent is still stale after the grace (at most 5 ms later).
STALL_S = 2 * P.PERIOD_S
RECEIVE_GRACE_S = 0.005
_ZERO6 = np.zeros(6)
_ZERO6.flags.writeable = False


class Series:
    """A float series in a preallocated array (doubles when full): no object per append."""

    def __init__(self, n: int = 4096):
        self._a = np.empty(max(int(n), 16))
        self.n = 0

    def add(self, x: float) -> None:
        if self.n == len(self._a):
            self._a = np.concatenate([self._a, np.empty(len(self._a))])
        self._a[self.n] = x
        self.n += 1

    def values(self) -> np.ndarray:
        return self._a[: self.n].copy()


class SetpointRing:
    """The last RING setpoints of one arm by seq (preallocated; what the tracking check and
    the recorder compare a state with: the setpoint its applied_seq names)."""

    def __init__(self, n: int = RING):
        self.seq = np.full(n, -1, dtype=np.int64)
        self.q = np.zeros((n, 6))

    def put(self, seq: int, q) -> None:
        i = seq % len(self.seq)
        self.seq[i] = seq
        self.q[i] = q

    def get(self, seq: int) -> np.ndarray | None:
        i = seq % len(self.seq)
        return self.q[i] if self.seq[i] == seq else None


@dataclass
class ExecConfig:
    start_tol: float = 0.01  #: [rad] max |q_measured - plan start| to start
    track_err_max: float = 0.05  #: [rad] max |q_measured - q_applied_setpoint| per joint
    stale_s: float = 0.05  #: [s] realtime: abort when an arm's state is older than this
    stale_lockstep_s: float = 2.0  #: [s] lockstep: the twin may be descheduled on a busy box
    ready_timeout: float = 15.0  #: [s] wait for the robots' liveliness and state
    gripper_timeout: float = 4.0  #: [s] stream time allowed for one gripper command
    gripper_settle_s: float = 0.2  #: [s] hold still after a gripper reports done
    window: int = 3  #: lockstep: setpoints sent ahead of the last applied one
    progress_every: float = 2.0  #: [s] of stream time between progress lines (0: none)
    rt_priority: bool = True  #: realtime: SCHED_FIFO / lower nice where permitted


class Abort(Exception):
    """Execution stopped; str() is the one-line reason."""


@dataclass
class Snapshot:
    """Measured state at a key moment (for offscreen rendering by replay)."""

    name: str
    t: float  #: [s] robot time
    q: dict  #: arm -> (6,)
    width: dict  #: arm -> [m]
    object_pose: tuple | None  #: (pos (3,), quat wxyz (4,)) or None


@dataclass
class Result:
    ok: bool
    reason: str  #: "completed" or why it aborted
    clock: str = ""
    ticks: int = 0
    stream_time_s: float = 0.0
    wall_time_s: float = 0.0
    abort_wall: float | None = None  #: time.time() when the abort was decided
    abort_phase: str = ""  #: name of the phase that was running when it aborted
    max_track_err_rad: dict = field(default_factory=dict)
    dropped_messages: dict = field(default_factory=dict)  #: robot-side counters per arm
    lateness_s: list = field(default_factory=list)  #: realtime: send time - schedule
    state_age_s: list = field(default_factory=list)  #: per period: the oldest arm's state age
    track_err_rad: list = field(default_factory=list)  #: per period: worst |q - q_applied|
    priority: str = ""  #: what realtime priority the stream ran with (one line)
    latency_s: dict = field(default_factory=dict)  #: setpoint -> state that applied it
    object_dropped: bool = False
    object_final: tuple | None = None  #: (pos, quat wxyz) last world/objects pose
    target: tuple | None = None  #: (pos, quat wxyz) of the task target, from the twin
    snapshots: list = field(default_factory=list)
    faults: dict = field(default_factory=dict)
    interrupted: bool = False  #: stopped by Ctrl-C
    #: realtime: checks after a stall of the stream's own loop that waited for the receive
    #: path before judging a state's age (RECEIVE_GRACE_S)
    stall_graces: int = 0


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


class _Stream:
    """State of one streaming run (internal)."""

    def __init__(
        self,
        plan: Plan,
        link: RobotLink,
        cfg: ExecConfig,
        recorder,
        lockstep: bool,
        clock=time.monotonic,
    ):
        self.plan, self.link, self.cfg, self.rec = plan, link, cfg, recorder
        self.lockstep = lockstep
        self.clock = clock  #: the link's arrival times (state_wall) are on this clock
        self.arms = list(link.arms)
        self.k = 0  # last sent seq
        self.t0_robot = {a: link.arms[a].state.t for a in self.arms}
        self.q_cmd = {a: np.asarray(plan.q_start[a], float).copy() for a in self.arms}
        self.sent_q = {a: SetpointRing() for a in self.arms}  # seq -> q
        self.max_err = dict.fromkeys(self.arms, 0.0)
        self.held = dict.fromkeys(self.arms, False)  # arm holds the object (after a grip)
        self.pacer = None if lockstep else Pacer(DT, max_late=10**9, clock=clock)
        self.late_now = 0.0  #: [s] realtime: how late this period's wait returned
        self.stall_graces = 0  #: realtime: stale-looking states re-judged after a stall
        self.paused_s = 0.0  #: [s] realtime: this process's own pause before the next check
        n = int(plan.duration / DT) + 4096
        self.lateness, self.ages, self.errs = Series(n), Series(n), Series(n)
        self._d = np.zeros(6)  # scratch for the tracking error
        self.stale_s = cfg.stale_lockstep_s if lockstep else cfg.stale_s
        self.phase_i = 0
        self.t_plan = 0.0
        self.next_progress = cfg.progress_every
        self.dropped = False
        self.window = cfg.window
        self.join_ticks = 50  # setpoints within which every robot must join the session

    # --- checks -----------------------------------------------------------------------------
    def _receive_after_stall(self, L, now: float) -> float:
        """The stream's own loop woke late: give the receive path up to RECEIVE_GRACE_S to
        deliver a state that arrived after `now`; returns the time the age is judged at."""
        self.stall_graces += 1
        self.link.wait_for(lambda: L.state_wall > now, RECEIVE_GRACE_S)
        return self.clock()

    def check(self) -> None:
        now = self.clock()
        worst_age = worst_err = 0.0
        for a in self.arms:
            L = self.link.arms[a]
            if not L.alive:
                raise Abort(f"robot '{a}' vanished (liveliness {self.link.prefix}/{a}/alive lost)")
            age = now - L.state_wall
            if age > self.stale_s and max(self.late_now, self.paused_s) > STALL_S:
                age = self._receive_after_stall(L, now) - L.state_wall
            worst_age = max(worst_age, age)
            if age > self.stale_s:
                lim = self.stale_s * 1000
                raise Abort(f"state of '{a}' is {age * 1000:.0f} ms old (limit {lim:.0f} ms)")
            s = L.state
            if s.session != self.link.session_id:
                if self.k > self.join_ticks:
                    raise Abort(
                        f"robot '{a}' did not start this session (mode {P.Mode(s.mode).name}, "
                        f"faults {P.describe_faults(s.faults)})"
                    )
                continue
            if s.mode in (P.Mode.HOLD, P.Mode.FAULT) or s.faults & ~int(P.Fault.CLAMPED):
                raise Abort(
                    f"robot '{a}' reports mode {P.Mode(s.mode).name}, "
                    f"faults {P.describe_faults(s.faults)}"
                )
            q_sp = self.sent_q[a].get(s.applied_seq)
            if q_sp is not None:
                d = self._d
                np.subtract(s.q, q_sp, out=d)
                err = float(np.abs(d, out=d).max())
                worst_err = max(worst_err, err)
                self.max_err[a] = max(self.max_err[a], err)
                if err > self.cfg.track_err_max:
                    raise Abort(
                        f"tracking error of '{a}' {err:.3f} rad > {self.cfg.track_err_max} rad"
                    )
            if self.held[a] and not s.gripper_flags & P.GripperFlag.HELD:
                self.dropped = True
                raise Abort(f"object dropped by '{a}' (gripper no longer holds it)")
        self.paused_s = 0.0
        self.ages.add(worst_age)
        self.errs.add(worst_err)

    # --- one period -------------------------------------------------------------------------
    def pace(self) -> None:
        if self.pacer is not None:
            self.late_now = self.pacer.wait()
            self.lateness.add(self.late_now)
            return
        k, L, sid, w = self.k, self.link, self.link.session_id, self.window
        ok = L.wait_for(
            lambda: (
                k < max(w, 1)
                or any(not x.alive for x in L.arms.values())
                or all(
                    x.state.session == sid and x.state.applied_seq >= k - w for x in L.arms.values()
                )
            ),
            self.stale_s,
        )
        if not ok:
            raise Abort(f"lockstep: the robot side applied nothing for {self.stale_s:.1f} s")

    def send(self, qd: dict | None = None) -> None:
        self.pace()
        self.check()
        self.k += 1
        for a in self.arms:
            v = _ZERO6 if qd is None or a not in qd else qd[a]
            self.link.send_servo(a, self.k, self.t0_robot[a] + self.k * DT, self.q_cmd[a], v)
            self.sent_q[a].put(self.k, self.q_cmd[a])
        if self.rec is not None:
            self.rec.tick(self)
        t_s = self.k * DT
        if self.cfg.progress_every and t_s >= self.next_progress:
            self.next_progress += self.cfg.progress_every
            dur = self.plan.duration
            ph = self.plan.phases[self.phase_i]
            err = max(self.max_err.values())
            _progress(
                f"  [{100 * min(self.t_plan / dur, 1) if dur else 100:5.1f}%] "
                f"phase {self.phase_i + 1}/{len(self.plan.phases)} {ph.kind:8s} '{ph.name}' "
                f"plan t {self.t_plan:6.2f}/{dur:.2f} s  max err {err * 1000:.1f} mrad"
            )

    def motion(self, ph) -> None:
        for a in ph.arms:
            if np.max(np.abs(ph.q[a][0] - self.q_cmd[a])) > 1e-3:
                raise Abort(f"plan: phase '{ph.name}' does not start where {a} is (gap > 1 mrad)")
        for i in range(1, len(ph.t)):
            for a in ph.arms:
                self.q_cmd[a] = np.asarray(ph.q[a][i], float)
            self.t_plan = ph.t0 + float(ph.t[i])
            self.send({a: ph.qd[a][i] for a in ph.arms})

    def gripper(self, ph) -> None:
        close = ph.kind == "grip"
        at = self.k + 1  # starts with the next setpoint (lockstep: a deterministic step)
        ids = {a: self.link.send_gripper(a, close, ph.width, ph.force, at) for a in ph.arms}
        self.window = 0  # lockstep: see DONE at the same step every run
        for a in ph.arms:
            self.held[a] = False
        if self.rec is not None:
            self.rec.event(self, f"{ph.kind} {'+'.join(ph.arms)}")
        limit = self.k + int(self.cfg.gripper_timeout / DT)

        def done(a: str) -> bool:
            s = self.link.arms[a].state
            return s.gripper_cmd_id == ids[a] and bool(s.gripper_flags & P.GripperFlag.DONE)

        while not all(done(a) for a in ph.arms):
            if self.k >= limit:
                raise Abort(f"gripper of {'+'.join(ph.arms)} did not finish '{ph.name}' in time")
            self.send()
        for _ in range(int(round(self.cfg.gripper_settle_s / DT))):  # let the grip force settle
            self.send()
        self.window = self.cfg.window
        for a in ph.arms:
            s = self.link.arms[a].state
            if close and not s.gripper_flags & P.GripperFlag.HELD:
                self.dropped = True
                raise Abort(
                    f"gripper of '{a}' closed on nothing in '{ph.name}' "
                    f"(width {s.gripper_width * 1000:.1f} mm)"
                )
            self.held[a] = close

    def snapshot(self, name: str) -> Snapshot:
        L = self.link
        return Snapshot(
            name=name,
            t=L.arms[self.arms[0]].state.t,
            q={a: L.arms[a].state.q.copy() for a in self.arms},
            width={a: L.arms[a].state.gripper_width for a in self.arms},
            object_pose=L.objects[1].get("object") if L.objects else None,
        )

    def hold(self) -> None:
        """The final setpoint: the last commanded q, flagged END (the robot holds there)."""
        k = self.k + 1
        for a in self.arms:
            if self.link.arms[a].alive:
                t = self.t0_robot[a] + k * DT
                self.link.send_servo(a, k, t, self.q_cmd[a], np.zeros(6), end=True)


def _snapshot_names(plan: Plan) -> dict[int, str]:
    """Phase index -> snapshot name: pick (first grip), handover (a grip by the other arm
    while the first still holds), place (last release)."""
    grips = [i for i, ph in enumerate(plan.phases) if ph.kind == "grip"]
    releases = [i for i, ph in enumerate(plan.phases) if ph.kind == "release"]
    out = {}
    if grips:
        out[grips[0]] = "pick"
        first_arms = set(plan.phases[grips[0]].arms)
        for i in grips[1:]:
            if not set(plan.phases[i].arms) & first_arms:
                out[i] = "handover"
                break
    if releases:
        out[releases[-1]] = "place"
    return out


def execute(plan: Plan, link: RobotLink, cfg: ExecConfig | None = None, recorder=None) -> Result:
    """Run a plan; never raises for execution problems (see Result.ok / .reason)."""
    cfg = cfg or ExecConfig()
    wall0 = time.monotonic()
    res = Result(ok=False, reason="")
    problem = link.wait_ready(cfg.ready_timeout)
    if problem:
        res.reason = problem
        return res
    link.query_info()
    clocks = {a: (L.info.clock if L.info else "realtime") for a, L in link.arms.items()}
    lockstep = all(c == "lockstep" for c in clocks.values())
    res.clock = "lockstep" if lockstep else "realtime"
    for a, L in link.arms.items():
        d = float(np.max(np.abs(L.state.q - plan.q_start[a])))
        if d > cfg.start_tol:
            res.reason = (
                f"refusing to start: '{a}' is {d:.4f} rad from the plan's start "
                f"(limit {cfg.start_tol} rad)"
            )
            return res
    link.declare_alive()
    st = _Stream(plan, link, cfg, recorder, lockstep)
    snaps = _snapshot_names(plan)
    if recorder is not None:
        recorder.begin(st)
    rt = None if lockstep else RealtimeMode(cfg.rt_priority)
    try:
        if rt is not None:
            t_setup = st.clock()
            res.priority = rt.enter()
            _progress(f"  {res.priority}")
            st.pacer = Pacer(DT, max_late=10**9, clock=st.clock)  # starts after the set-up
            # the set-up (a full collection holds the GIL for up to a few 100 ms on a busy
            # machine) paused the receive path too: the first check gives it the grace
            st.paused_s = st.clock() - t_setup
        for i, ph in enumerate(plan.phases):
            st.phase_i = i
            if ph.is_motion:
                st.motion(ph)
            else:
                st.gripper(ph)
            if i in snaps:
                res.snapshots.append(st.snapshot(snaps[i]))
            if rt is not None:
                gc.collect(1)  # young objects only, between phases (the rest is frozen)
        # settle: stream holds for a moment so the final state reflects the last setpoint
        for _ in range(int(0.1 / DT)):
            st.send()
        res.ok, res.reason = True, "completed"
    except Abort as e:
        res.abort_wall = time.time()
        res.reason = str(e)
        res.abort_phase = plan.phases[st.phase_i].name if plan.phases else ""
    except KeyboardInterrupt:
        res.abort_wall = time.time()
        res.reason = "interrupted (Ctrl-C)"
        res.interrupted = True
    finally:
        st.hold()
        if rt is not None:
            rt.leave()
    res.object_dropped = st.dropped
    res.ticks = st.k
    res.stream_time_s = st.k * DT
    res.wall_time_s = time.monotonic() - wall0
    res.max_track_err_rad = st.max_err
    res.stall_graces = st.stall_graces
    res.lateness_s = st.lateness.values() if not lockstep else []
    res.state_age_s = st.ages.values()
    res.track_err_rad = st.errs.values()
    res.latency_s = {a: list(L.latency_s) for a, L in link.arms.items()}
    res.dropped_messages = {a: (L.state.dropped if L.state else None) for a, L in link.arms.items()}
    res.faults = {
        a: P.describe_faults(L.state.faults) if L.state else "n/a" for a, L in link.arms.items()
    }
    if link.objects:
        res.object_final = link.objects[1].get("object")
        res.target = link.objects[1].get("target")
    if recorder is not None:
        recorder.end(st, res)
    return res
