"""The executor's 500 Hz stream: the one streamer of this project.

`Stream(link, cfg, lockstep)` sends one setpoint per arm every 2 ms (P.PERIOD_S) and checks
the robots before each: realtime on a drift-free schedule (link.robot_side.Pacer, on the
injected clock), lockstep as fast as the twin applies them (at most `cfg.window` setpoints
ahead). Both the plan executor (`executor.run.execute`) and calibration's moves
(`calibration.stream.Streamer`) stream through it, with the same checks and the limits of
one `ExecConfig`: a vanished robot, a state older than `cfg.stale_s` (realtime; judged after
RECEIVE_GRACE_S when this process itself stalled) or `cfg.stale_lockstep_s` (lockstep), a
robot that did not join the session, a robot in HOLD or FAULT, a tracking error over
`cfg.track_err_max`, a dropped object. A failed check raises `Abort`.

Used as a context manager: realtime, entering it enters `link.robot_side.RealtimeMode` (the
priority, the frozen and disabled garbage collector, the short switch interval: the same set-up
as the twin server's and the bridges' loops) and starts the Pacer after that set-up; leaving it
sends the final hold setpoint (END) and leaves realtime mode.
"""

from __future__ import annotations

import gc
import os
import time
from dataclasses import dataclass

import numpy as np

from link import protocol as P
from link.robot_side import Pacer, RealtimeMode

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
JOIN_TICKS = 50  #: setpoints within which every robot must join the session
_ZERO6 = np.zeros(6)
_ZERO6.flags.writeable = False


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


#: [ms/s] CPU time the hypervisor took (/proc/stat steal) above which a realtime abort is
#: said to have the machine as a likely cause
STEAL_BUSY_MS_PER_S = 50.0


def read_steal_s() -> float | None:
    """[s] CPU time the hypervisor has taken from this machine's CPUs since boot (the `steal`
    column of /proc/stat's first line, all CPUs), or None where there is none."""
    try:
        with open("/proc/stat") as f:
            cols = f.readline().split()
    except OSError:
        return None
    if len(cols) < 9 or cols[0] != "cpu":
        return None
    return int(cols[8]) / os.sysconf("SC_CLK_TCK")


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


def connect(link, cfg: ExecConfig) -> bool:
    """Wait for every arm's liveliness and state, read its info; returns whether every arm
    runs on the lockstep clock. Raises Abort (the missing robots) after cfg.ready_timeout."""
    problem = link.wait_ready(cfg.ready_timeout)
    if problem:
        raise Abort(problem)
    link.query_info()
    clocks = [L.info.clock if L.info else "realtime" for L in link.arms.values()]
    return all(c == "lockstep" for c in clocks)


class Stream:
    """One streaming session to every arm of a link (see the module docstring).

    q_start {arm: (6,)}: the first commanded q (default: each arm's measured q). n_ticks:
    the expected number of setpoints (sizes the per-period series). clock: the clock of the
    link's arrival times (`state_wall`) and of the realtime Pacer; sleep: the Pacer's sleep
    (a test's fake clock advances in it; None: time.sleep). `send` paces, checks and
    sends one period; the caller sets `q_cmd` first. Subclasses add per-period work in
    `after_send` (the plan executor: the recorder's row, progress lines)."""

    def __init__(
        self,
        link,
        cfg: ExecConfig,
        lockstep: bool,
        q_start: dict | None = None,
        n_ticks: int = 0,
        clock=time.monotonic,
        sleep=None,
        steal=read_steal_s,
    ):
        self.link, self.cfg = link, cfg
        self.steal = steal  #: () -> CPU seconds the hypervisor took so far (or None)
        self._steal0, self._wall0 = steal(), clock()
        self.lockstep = lockstep
        self.clock = clock  #: the link's arrival times (state_wall) are on this clock
        self.sleep = sleep  #: the realtime Pacer's sleep (None: time.sleep)
        self.arms = list(link.arms)
        self.k = 0  # last sent seq
        self.t0_robot = {a: link.arms[a].state.t for a in self.arms}
        if q_start is None:
            q_start = {a: link.arms[a].state.q for a in self.arms}
        self.q_cmd = {a: np.asarray(q_start[a], float).copy() for a in self.arms}
        self.sent_q = {a: SetpointRing() for a in self.arms}  # seq -> q
        self.max_err = dict.fromkeys(self.arms, 0.0)
        self.held = dict.fromkeys(self.arms, False)  # arm holds the object (after a grip)
        self.pacer = None if lockstep else self._pacer()
        self.late_now = 0.0  #: [s] realtime: how late this period's wait returned
        self.stall_graces = 0  #: realtime: stale-looking states re-judged after a stall
        self.paused_s = 0.0  #: [s] realtime: this process's own pause before the next check
        n = int(n_ticks) + 4096
        self.lateness, self.ages, self.errs = Series(n), Series(n), Series(n)
        self._d = np.zeros(6)  # scratch for the tracking error
        self.stale_s = cfg.stale_lockstep_s if lockstep else cfg.stale_s
        self.dropped = False
        self.window = cfg.window
        self.join_ticks = JOIN_TICKS
        self.priority = ""  #: realtime: what priority the stream got (RealtimeMode's note)
        self._rt: RealtimeMode | None = None

    # --- realtime set-up and the final hold -------------------------------------------------
    def _pacer(self) -> Pacer:
        """Realtime: deadlines k * DT from now, never re-anchored (a late stream catches up)."""
        return Pacer(DT, max_late=10**9, clock=self.clock, sleep=self.sleep)

    def __enter__(self) -> Stream:
        if not self.lockstep:
            t_setup = self.clock()
            self._rt = RealtimeMode(self.cfg.rt_priority)
            self.priority = self._rt.enter()
            self.pacer = self._pacer()  # starts after the set-up
            # the set-up (a full collection holds the GIL for up to a few 100 ms on a busy
            # machine) paused the receive path too: the first check gives it the grace
            self.paused_s = self.clock() - t_setup
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.hold()
        finally:
            if self._rt is not None:
                self._rt.leave()
                self._rt = None

    def collect_young(self) -> None:
        """Realtime: a young-generation collection (the rest is frozen); call it where a
        pause of a few ms costs nothing (between phases, after a move)."""
        if self._rt is not None:
            gc.collect(1)

    def machine_note(self) -> str:
        """Realtime: when this machine rather than the plan may have ended the stream (this
        loop woke more than STALL_S late, or the hypervisor took more than
        STEAL_BUSY_MS_PER_S of CPU since the stream started), a note to append to the abort's
        line; else (and in lockstep) ""."""
        if self.lockstep:
            return ""
        late = self.lateness.values()
        max_late = float(late.max()) if len(late) else 0.0
        steal1, wall = self.steal(), self.clock() - self._wall0
        rate = None
        if steal1 is not None and self._steal0 is not None and wall > 0:
            rate = 1000.0 * (steal1 - self._steal0) / wall
        if max_late <= STALL_S and (rate is None or rate <= STEAL_BUSY_MS_PER_S):
            return ""
        took = "" if rate is None else f", the hypervisor took {rate:.0f} ms/s of its CPU"
        return (
            f" (this machine was busy: the stream woke up to {max_late * 1000:.0f} ms late{took}; "
            "FAST=1 or --lockstep streams in lockstep, which load cannot break)"
        )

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
        """Wait for the period, check, send `q_cmd` (velocity qd[arm], else zero) to every
        arm as setpoint k + 1."""
        self.pace()
        self.check()
        self.k += 1
        for a in self.arms:
            v = _ZERO6 if qd is None or a not in qd else qd[a]
            self.link.send_servo(a, self.k, self.t0_robot[a] + self.k * DT, self.q_cmd[a], v)
            self.sent_q[a].put(self.k, self.q_cmd[a])
        self.after_send()

    def after_send(self) -> None:
        """Per-period work after the setpoints went out (none here)."""

    def hold(self) -> None:
        """The final setpoint: the last commanded q, flagged END (the robot holds there)."""
        k = self.k + 1
        for a in self.arms:
            if self.link.arms[a].alive:
                t = self.t0_robot[a] + k * DT
                self.link.send_servo(a, k, t, self.q_cmd[a], np.zeros(6), end=True)
