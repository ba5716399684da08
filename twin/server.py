"""`python -m twin serve TASK`: the MuJoCo twin behind the robot-side protocol.

Both arms of one physics answer as `<prefix>/left` and `<prefix>/right` (link.robot_side:
the same rules as the UR bridges), and the object pose goes out on `<prefix>/world/objects`.
`--secure CONFIG` listens with user/password authentication and the cell's ACL
(link.secure, docs/deploy.md); `--applied-log PATH` writes every applied setpoint on exit.

Clocks:
- realtime: one 2 ms physics step per wall-clock period (drift-free schedule, a sleep-then-spin
  wait, link.robot_side.Pacer), like a robot; queued setpoints are applied in order (a short
  backlog, see REALTIME_BACKLOG). When the loop fell behind (descheduled on a busy machine)
  it runs the missed steps back to back, at most CATCHUP_MAX per batch, and counts them; the
  states go out once per batch, right after the physics and before anything else. A period
  without a new setpoint extrapolates the last one briefly, then holds it without velocity
  feed-forward (TwinArm.no_setpoint). The loop runs inside link.robot_side.RealtimeMode, the
  set-up the bridges and the executor's stream use: SCHED_FIFO (or a lower nice value) where
  the system allows it, the garbage collector frozen after set-up and collections only in
  idle time, a short GIL switch interval (docs/realtime.md).
- lockstep: while an executor streams, the physics advances only with setpoints: each
  setpoint (one per arm) moves simulated time by its t minus the previous setpoint's t
  (at least one step). Deterministic and as fast as the CPU allows. With no setpoints for
  `idle_after` seconds the twin holds with simulated time standing still (states are still
  published every 10 ms), so every run starts from the same state.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time

import numpy as np

from link import protocol as P
from link.robot_side import ArmServer, Pacer, Reading, RealtimeMode
from link.secure import SecureConfig, open_secure_session
from link.zenoh_cfg import DEFAULT_ENDPOINT, DEFAULT_LEASE_MS, open_session
from twin.cell import ARMS
from twin.lockstep import apply_next, arm_info

OBJECTS_EVERY = 10  #: publish world objects every n physics steps (50 Hz)
GRIP_EMPTY_WIDTH = 0.004  #: [m] a close that stalls below this holds nothing
GRIP_OPEN_TOL = 0.002  #: [m] an open command is done within this of its width
GRIP_STALL_SPEED = 0.002  #: [m/s] width speed below which a closing gripper has stalled
IDLE_PUBLISH = 0.01  #: [s] lockstep idle: state period while time stands still
REALTIME_BACKLOG = 25  #: realtime: setpoints applied in order after a hiccup (50 ms)
JOIN_WAIT = 0.2  #: [s] lockstep: wait up to this long for every arm to join a new session
GRIP_MIN_TIME = 0.06  #: [s] a gripper command is not done before this
CATCHUP_MAX = 10  #: realtime: at most this many late 2 ms steps back to back in one batch
GC_EVERY = 500  #: realtime: a garbage collection at most every n periods, in idle time only
GC_SLACK_S = 0.001  #: [s] ... and only when at least this long is left before the deadline
#: realtime: a period without a new setpoint extrapolates the last one with its velocity for
#: up to this many periods (network jitter), then holds there with no velocity feed-forward
FF_PERIODS = 2


class TwinArm:
    """ArmBackend of one twin arm; the physics is stepped by the server."""

    def __init__(self, twin, arm: str):
        from twin.gripper import gripper_geometry

        self.twin, self.arm = twin, arm
        self.stroke = gripper_geometry().stroke
        self.cmd: P.GripperCommand | None = None
        self.cmd_time = 0.0
        self.width_prev = twin.gripper_width(arm)
        self.width_speed = 0.0
        self.close_done = False
        self._q_last: np.ndarray | None = None  # the last setpoint applied (realtime)
        self._qd_last = np.zeros(6)
        self.missed = 0  #: realtime: periods since the last setpoint

    def read(self) -> Reading:
        tw = self.twin
        return Reading(
            t=tw.time,
            q=tw.get_q(self.arm),
            qd=tw.get_qd(self.arm),
            gripper_width=tw.gripper_width(self.arm),
            gripper_flags=self.gripper_flags(),
        )

    def servo(self, q, qd) -> None:
        self.twin.command(self.arm, q, qd)
        self._q_last, self._qd_last, self.missed = q, qd, 0

    def hold(self) -> None:
        self.twin.command(self.arm, self.twin.servos[self.arm].q_ref.copy(), np.zeros(6))
        self._q_last = None

    def no_setpoint(self) -> None:
        """Realtime: this period brought no setpoint. A setpoint's velocity feed-forward is
        valid for its own period (servoJ's t = 2 ms; servoJ itself ignores velocities):
        extrapolate it for FF_PERIODS periods, then hold there with none. Kept on, a stale
        feed-forward drives the joint kv * v / kp past its last setpoint (45 mrad at
        1 rad/s in 100 ms), which an executor stalled by the machine reads as a tracking
        error."""
        if self._q_last is None:
            return
        self.missed += 1
        if self.missed <= FF_PERIODS:
            dt = self.twin.dt * self.missed
            self.twin.command(self.arm, self._q_last + self._qd_last * dt, self._qd_last)
        elif self.missed == FF_PERIODS + 1:
            dt = self.twin.dt * FF_PERIODS
            self.twin.command(self.arm, self._q_last + self._qd_last * dt, np.zeros(6))

    def gripper(self, cmd: P.GripperCommand) -> None:
        self.cmd, self.cmd_time = cmd, self.twin.time
        self.close_done = False
        self.twin.gripper(self.arm, cmd.close, cmd.width)

    def after_step(self) -> None:
        w = self.twin.gripper_width(self.arm)
        self.width_speed = 0.8 * self.width_speed + 0.2 * abs(w - self.width_prev) / self.twin.dt
        self.width_prev = w

    def gripper_flags(self) -> int:
        c = self.cmd
        if c is None:
            return int(P.GripperFlag.DONE)
        w = self.width_prev
        settled = self.twin.time - self.cmd_time >= GRIP_MIN_TIME
        if c.close:
            # done once the fingers stalled; from then on HELD while they stay apart (the
            # width wobbles a little when the held object swings: that is not a drop)
            self.close_done = self.close_done or (settled and self.width_speed < GRIP_STALL_SPEED)
            if not self.close_done:
                return int(P.GripperFlag.MOVING)
            f = P.GripperFlag.DONE
            if w > GRIP_EMPTY_WIDTH:
                f |= P.GripperFlag.HELD
            return int(f)
        target = self.stroke if c.width is None else c.width
        done = settled and (abs(w - target) < GRIP_OPEN_TOL or self.width_speed < GRIP_STALL_SPEED)
        return int(P.GripperFlag.DONE if done else P.GripperFlag.MOVING)


class TwinServer:
    """The twin, its two ArmServers and the objects publisher on one Zenoh session."""

    def __init__(
        self,
        task: str,
        listen: str = DEFAULT_ENDPOINT,
        prefix: str = P.DEFAULT_PREFIX,
        lockstep: bool = False,
        setpoint_timeout: float | None = None,
        idle_after: float = 0.2,
        lease_ms: int = DEFAULT_LEASE_MS,
        secure: SecureConfig | None = None,
        applied_log: int = 0,
        rt_priority: bool = True,
        audit=None,
    ):
        """secure: listen with authentication and the cell's ACL (link.secure; its prefix
        wins). applied_log: keep the last this many applied setpoints per arm. rt_priority:
        realtime clock: raise the process to SCHED_FIFO / a lower nice where permitted.
        audit: a started link.audit.RobotAudit: drops, holds and the session's peers."""
        from twin.gripper import gripper_geometry
        from twin.sim import Twin

        self.twin = Twin(task)
        self.lockstep = lockstep
        self.idle_after = idle_after
        self.rt_priority = rt_priority
        self.priority_note = ""
        self.rt_stats = {"periods": 0, "late_steps": 0, "batches": 0, "max_batch": 0}
        self.pacer: Pacer | None = None
        self.prefix = prefix
        self.stop_event = threading.Event()
        self._wake = threading.Event()
        if secure is not None:
            prefix = self.prefix = secure.prefix
            self.session = open_secure_session(secure, listen=[listen], lease_ms=lease_ms)
        else:
            self.session = open_session(listen=[listen], lease_ms=lease_ms)
        if audit is not None:
            audit.attach(self.session)
        g = gripper_geometry()
        lim = P.ur12e_limits()
        clock = "lockstep" if lockstep else "realtime"
        timeout = setpoint_timeout if setpoint_timeout is not None else (0.5 if lockstep else 0.1)
        self.backends = {a: TwinArm(self.twin, a) for a in ARMS}
        self.arms: dict[str, ArmServer] = {}
        for a in ARMS:
            info = arm_info(self.twin, a, clock)
            self.arms[a] = ArmServer(
                self.session,
                a,
                self.backends[a],
                lim,
                info,
                prefix=prefix,
                setpoint_timeout=timeout,
                gripper_stroke=g.stroke,
                on_setpoint=self._wake.set,
                max_backlog=REALTIME_BACKLOG,
                applied_log=applied_log,
                audit=audit.arm_hook(a) if audit is not None else None,
            )
        self._objects_pub = self.session.declare_publisher(P.objects_key(prefix))
        self.steps = 0

    # --- physics ----------------------------------------------------------------------------
    def _step(self, n: int = 1) -> None:
        for _ in range(n):
            self._physics_step()
            if self.steps % OBJECTS_EVERY == 0:
                self._publish_objects()

    def _physics_step(self) -> None:
        self.twin.step()
        for b in self.backends.values():
            b.after_step()
        self.steps += 1

    def _publish_objects(self) -> None:
        self._objects_pub.put(P.encode_objects(self.twin.time, self.twin.world_poses()))

    def _publish(self) -> None:
        for s in self.arms.values():
            s.publish()

    # --- loops ------------------------------------------------------------------------------
    def _realtime_period(self, n: int = 1) -> None:
        """n physics periods back to back (n > 1: catching up), each applying its setpoint;
        the states go out first, then the objects when a multiple of OBJECTS_EVERY passed."""
        steps0 = self.steps
        for _ in range(n):
            for a, s in self.arms.items():
                applied = s.counters.applied
                s.tick_realtime()
                if s.counters.applied == applied:
                    self.backends[a].no_setpoint()
            self._physics_step()
        self._publish()
        if self.steps // OBJECTS_EVERY != steps0 // OBJECTS_EVERY:
            self._publish_objects()

    def _realtime_loop(self, pacer: Pacer | None = None) -> None:
        """Until stop_event: a period (or a batch of late ones), then wait for the next
        deadline (pacer: injected by tests with a fake clock)."""
        pacer = self.pacer = pacer or Pacer(self.twin.dt)
        st = self.rt_stats
        n = 1
        while not self.stop_event.is_set():
            self._realtime_period(n)
            st["periods"] += 1
            if st["periods"] % GC_EVERY == 0:
                left = pacer.t0 + (pacer.k + 1) * pacer.period - pacer.clock()
                if left > GC_SLACK_S:  # young objects; all of them once a minute
                    gc.collect(2 if st["periods"] % (60 * GC_EVERY) == 0 else 1)
            pacer.wait()
            n = 1 + pacer.catch_up(CATCHUP_MAX - 1)
            if n > 1:
                st["late_steps"] += n - 1
                st["batches"] += 1
                st["max_batch"] = max(st["max_batch"], n)
        st["reanchors"] = pacer.overruns

    def _lockstep_ready(self) -> bool:
        """Every tracking arm has a queued setpoint (and at least one arm is tracking)."""
        arms = self.arms.values()
        tracking = [s for s in arms if s.tracking]
        if not tracking or not all(s.has_pending() for s in tracking):
            return False
        # a session just started on one arm: give the other arms a moment to join it
        joining = [s for s in arms if s.mode == P.Mode.IDLE]
        started = max(s.session_start for s in tracking)
        return not joining or time.monotonic() - started > JOIN_WAIT

    def _lockstep_step(self) -> None:
        self._step(apply_next(self.arms.values(), self.twin.dt))
        self._publish()

    def _watch_parent(self, ppid: int) -> None:
        while not self.stop_event.wait(0.25):
            if os.getppid() != ppid:  # the parent died without stopping us
                print("twin: parent process gone, stopping", file=sys.stderr, flush=True)
                self.stop_event.set()

    def serve(self, exit_with_parent: bool = False) -> None:
        """Run until stop_event is set (or, with exit_with_parent, the parent process dies)."""
        if exit_with_parent:
            threading.Thread(target=self._watch_parent, args=(os.getppid(),), daemon=True).start()
        if not self.lockstep:
            # the bridges' and the executor's realtime set-up (collections only between
            # periods with time to spare: the loop's GC_EVERY)
            with RealtimeMode(self.rt_priority) as rt:
                self.priority_note = rt.note
                print(f"twin: {self.priority_note}", file=sys.stderr, flush=True)
                self._realtime_loop()
            return
        last_active = 0.0
        while not self.stop_event.is_set():
            if self._lockstep_ready():
                self._lockstep_step()
                last_active = time.monotonic()
                continue
            tracking = any(s.tracking for s in self.arms.values())
            if tracking and time.monotonic() - last_active < self.idle_after:
                self._wake.wait(P.PERIOD_S)  # waiting for the other arm's setpoint / the next one
                self._wake.clear()
                if not self._lockstep_ready():
                    for s in self.arms.values():
                        s.check_timeout()
                continue
            # idle: time stands still (the run starts from the same state every time);
            # states still go out so that the executor sees a live robot
            for s in self.arms.values():
                s.check_timeout()
                s.service_gripper()
            self._publish()
            self._wake.wait(IDLE_PUBLISH)
            self._wake.clear()

    def close(self) -> None:
        for s in self.arms.values():
            s.close()
        self.session.close()


def add_serve_parser(subparsers) -> None:
    s = subparsers.add_parser("serve", help="serve the twin over Zenoh (the robot protocol)")
    s.add_argument("task", help="built-in task name or task file path")
    clock = s.add_mutually_exclusive_group()
    clock.add_argument("--realtime", action="store_true", help="paced to the wall clock (default)")
    clock.add_argument("--lockstep", action="store_true", help="time advances with setpoints")
    s.add_argument(
        "--listen", default=DEFAULT_ENDPOINT, help=f"endpoint (default {DEFAULT_ENDPOINT})"
    )
    s.add_argument("--prefix", default=P.DEFAULT_PREFIX, help="key prefix (default bicell)")
    s.add_argument(
        "--setpoint-timeout",
        type=float,
        default=None,
        help="[s] hold after this long without setpoints (default 0.1 realtime, 0.5 lockstep)",
    )
    s.add_argument("--lease-ms", type=int, default=DEFAULT_LEASE_MS, help="Zenoh lease [ms]")
    s.add_argument(
        "--exit-with-parent", action="store_true", help="stop when the parent process dies"
    )
    s.add_argument(
        "--no-rt-priority",
        action="store_true",
        help="realtime: keep normal scheduling (default: SCHED_FIFO or nice where permitted)",
    )
    s.add_argument(
        "--secure",
        default=None,
        metavar="CONFIG",
        help="robot-side secure config (YAML: users file, the cell's ACL; docs/deploy.md)",
    )
    s.add_argument(
        "--applied-log",
        default=None,
        metavar="PATH",
        help="on exit, write every applied setpoint (arm, session, seq, q) as JSON lines",
    )
    s.add_argument(
        "--audit",
        default=None,
        metavar="PATH",
        help="with --secure: append the audit log (refused peers, drops, holds) here, mode "
        "0600 (default: audit.log beside stderr's file when stderr is one, as under "
        "executor sim; the console gets it rate-limited either way; docs/deploy.md)",
    )
    s.set_defaults(fn=_serve)


APPLIED_LOG_MAX = 300_000  #: applied setpoints kept per arm for --applied-log (10 min at 500 Hz)


def write_applied_log(server: TwinServer, path) -> None:
    """JSON lines {"arm", "session", "seq", "wall", "q"}, written atomically."""
    import json

    from twin.files import atomic_write

    lines = [
        json.dumps(
            {"arm": a, "session": x.session, "seq": x.seq, "wall": x.wall, "q": x.q.tolist()}
        )
        for a, s in server.arms.items()
        for x in s.applied
    ]
    atomic_write(path, "".join(f"{ln}\n" for ln in lines))


def _serve(args) -> int:
    import zenoh

    from link.audit import RobotAudit, beside_console
    from link.secure import SecureConfigError, load_secure

    secure = audit = None
    if args.secure is not None:
        try:
            secure = load_secure(args.secure, role="robot")
        except SecureConfigError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        if args.prefix not in (P.DEFAULT_PREFIX, secure.prefix):
            print(
                f"error: --prefix {args.prefix} but {args.secure} says {secure.prefix}",
                file=sys.stderr,
            )
            return 2
    if args.audit is not None and secure is None:
        print("error: --audit needs --secure (the audit log is the secure cell's)", file=sys.stderr)
        return 2
    if secure is not None:
        path = args.audit or beside_console("audit.log")
        try:
            audit = RobotAudit(path, name="twin").start()
        except OSError as e:
            print(f"error: cannot write the audit log {path}: {e.strerror}", file=sys.stderr)
            return 2
    try:
        server = TwinServer(
            args.task,
            listen=args.listen,
            prefix=args.prefix,
            lockstep=args.lockstep,
            setpoint_timeout=args.setpoint_timeout,
            lease_ms=args.lease_ms,
            secure=secure,
            applied_log=APPLIED_LOG_MAX if args.applied_log else 0,
            rt_priority=not args.no_rt_priority,
            audit=audit,
        )
    except zenoh.ZError as e:
        if audit is not None:
            audit.close()
        print(f"error: cannot listen on {args.listen}: {str(e).split(' at ')[0]}", file=sys.stderr)
        return 3

    def _stop(*_):
        server.stop_event.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    mode = "lockstep" if args.lockstep else "realtime"
    auth = ", authenticated" if secure else ""
    where = secure.endpoint(args.listen) if secure else args.listen
    sec = f"; {secure.describe()}" if secure else "; no authentication, no acl"
    print(
        f"twin serving {args.task} ({mode}{auth}) on {where} prefix {server.prefix}{sec}",
        flush=True,
    )
    try:
        server.serve(exit_with_parent=args.exit_with_parent)
    finally:
        server.close()
        if audit is not None:
            audit.close()
        if args.applied_log:
            write_applied_log(server, args.applied_log)
        a = server.arms
        d = {k: (v.counters.dropped, v.last_error) for k, v in a.items()}
        f = {k: v.counters.foreign for k, v in a.items()}
        holds = {k: [why for _, why in v.hold_reasons[-3:]] for k, v in a.items()}
        print(
            f"twin stopped after {server.steps} steps; dropped {d}; foreign {f}; holds {holds}",
            file=sys.stderr,
            flush=True,
        )
        if not args.lockstep:
            r = server.rt_stats
            print(
                f"twin realtime: {r['periods']} periods, {r['late_steps']} steps caught up late "
                f"in {r['batches']} batches (max {r['max_batch']} steps), "
                f"{r.get('reanchors', 0)} re-anchors; {server.priority_note}",
                file=sys.stderr,
                flush=True,
            )
    return 0
