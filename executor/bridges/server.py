"""The bridge's robot side: link.robot_side's ArmServer with what a real arm adds.

The rules are the twin's (link.arm_core: validation, session ownership, hold on a violation,
on setpoints stopping, on the executor's token gone, on a hold command, on a robot stop).
`BridgeArmServer` adds:
- the robot-reported stop (protective/emergency stop, robot not running) is seen *before*
  the period's setpoint is applied (`observe`), so no servoJ follows it;
- clamping: a servoJ target never moves farther per period than the joint speed limit
  (`vmax * period`, what the controller can follow); a setpoint that had to be clamped
  latches the CLAMPED bit (bit 11) and is counted;
- one servoJ every period while tracking: the period's setpoint (a backlog after a network
  hiccup is applied in order and drained, as on the twin), else the last target again.

`serve()` is the 500 Hz loop: initPeriod, read the robot, apply, publish, waitPeriod on a
drift-free schedule (see `PeriodClock`). It runs as the executor's and the twin's loops do
(docs/realtime.md), inside the same link.robot_side.RealtimeMode: SCHED_FIFO or a lower
nice value for its thread and Zenoh's where permitted (one line on stderr says what it got),
the set-up's objects frozen out of the garbage collector, a short GIL switch interval.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import sys
import threading
import time

import numpy as np

from link import protocol as P
from link.robot_side import ArmServer, RealtimeMode

DIAG_EVERY = 50  #: periods between diagnostics on `<prefix>/<arm>/ur` (10 Hz)
MAX_LATE = 0.05  #: [s] behind schedule by more than this: re-anchor (never burst servoJ)


class BridgeArmServer(ArmServer):
    """ArmServer for a real arm (see the module docstring). backend: UrArm or UrDryRun."""

    def __init__(self, *args, **kwargs):
        # before ArmServer.__init__: its subscribers may call back at once
        self.clamped = 0  #: setpoints clamped to the joint speed limit
        self.first_clamped_seq = 0
        self._target: np.ndarray | None = None  # last servoJ target of this session
        self._loop_session: int | None = None
        kwargs.setdefault("hold_on_violation", True)
        super().__init__(*args, **kwargs)

    @property
    def holds(self) -> list[tuple[float, str]]:
        """(clock time, why) of every servoStop."""
        return self.hold_reasons

    # --- loop thread ------------------------------------------------------------------------
    def _clamp(self, q: np.ndarray) -> np.ndarray:
        prev = self._q_meas if self._target is None else self._target
        step = self.limits.period_step()
        d = q - prev
        if np.all(np.abs(d) <= step):
            return q
        return prev + np.clip(d, -step, step)

    def apply(self, sp: P.Servo) -> None:
        if self.mode != P.Mode.TRACKING:
            return
        q = self._clamp(sp.q)
        if q is not sp.q:
            with self._lock:
                self.faults |= int(P.Fault.CLAMPED)
            self.clamped += 1
            self.first_clamped_seq = self.first_clamped_seq or sp.seq
            sp = dataclasses.replace(sp, q=q)
        self._target = q.copy()
        super().apply(sp)

    def tick(self) -> None:
        """One period: begin a new session, apply (or repeat), hold if asked, gripper."""
        if self.session_id != self._loop_session and self.tracking:
            self._loop_session = self.session_id
            self._target = None
            self.backend.begin_session()
        sp = self.take_realtime()  # judges a lost executor token first
        if sp is not None:
            self.apply(sp)
        elif self.tracking and self._target is not None:
            self.backend.servo(self._target, np.zeros(6))  # keep the controller fed
        self.check_timeout()  # servoStop when a hold was asked for (any thread)
        self.service_gripper()

    def diagnostics(self) -> bytes:
        b = self.backend
        return json.dumps(
            {
                "v": P.VERSION,
                "tcp_pose": [float(x) for x in getattr(b, "tcp_pose", np.zeros(6))],
                "safety_mode": getattr(b, "safety_mode", None),
                "robot_mode": getattr(b, "robot_mode", None),
                "stop_reason": getattr(b, "stop_reason", ""),
                "dry_run": bool(getattr(b, "dry_run", False)),
                "clamped": self.clamped,
                "servo_failures": getattr(b, "servo_failures", 0),
                "mode": P.Mode(self.mode).name,
                "faults": P.describe_faults(self.faults),
            }
        ).encode()


class PeriodClock:
    """Drift-free 500 Hz schedule through the backend's initPeriod/waitPeriod.

    ur_rtde's `waitPeriod(t)` sleeps until `t + period`; passing `t0 + k * period` instead of
    a fresh `initPeriod()` each cycle keeps the average rate exact. If the time point does
    not support arithmetic, falls back to the classic initPeriod-per-cycle pattern."""

    def __init__(self, backend, period: float = P.PERIOD_S):
        self.b, self.period = backend, period
        self.overruns = 0  #: re-anchored after falling behind by more than MAX_LATE
        self._dt = datetime.timedelta(seconds=period)
        self._anchor()

    def _anchor(self) -> None:
        self.t0, self.k, self.wall0 = self.b.init_period(), 0, time.monotonic()

    def start(self):
        """Time point of this cycle's start."""
        try:
            return self.t0 + self.k * self._dt
        except TypeError:
            return self.b.init_period()

    def wait(self, t_start) -> None:
        self.b.wait_period(t_start)
        self.k += 1
        if time.monotonic() - (self.wall0 + self.k * self.period) > MAX_LATE:
            self.overruns += 1
            self._anchor()


def serve(server: BridgeArmServer, diag_pub, stop: threading.Event) -> PeriodClock:
    """The bridge loop until `stop` is set."""
    with RealtimeMode(disable_gc=False) as rt:  # long-running: the collector stays on
        print(f"bridge {server.arm}: {rt.note}", file=sys.stderr, flush=True)
        return _serve(server, diag_pub, stop)


def _serve(server: BridgeArmServer, diag_pub, stop: threading.Event) -> PeriodClock:
    b = server.backend
    clock = PeriodClock(b)
    n = 0
    while not stop.is_set():
        t_start = clock.start()
        r = b.read()
        server.observe(r)
        server.tick()
        server.publish(b.refresh(r))  # the gripper (and a dry run's echo) after this period
        n += 1
        if diag_pub is not None and n % DIAG_EVERY == 0:
            diag_pub.put(server.diagnostics())
        clock.wait(t_start)
    return clock
