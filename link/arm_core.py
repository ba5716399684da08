"""The robot side's rules for one arm, without Zenoh: a state machine fed with message bytes.

`ArmCore` decodes and validates every message with `link.protocol`, owns the session rules,
the hold decisions and the setpoint queue, and reads time only from its injected `clock`
(`time.monotonic` by default), so every rule is tested exactly on a fake clock
(tests/link/). `link.robot_side.ArmServer` puts it on a Zenoh session; the twin server and
the UR bridge drive it.

Rules (docs/protocol.md, "Sessions, ownership and hold"):
- A session is owned by the executor whose id it carries. While a session is tracking,
  servo and gripper messages of another session id are dropped and counted as FOREIGN: they
  never latch a fault on the owner's session and never hold it. A malformed message is the
  owner's only when its header carries the owner's session id (servo: version, type and the
  u32 session at byte 4 readable; gripper: JSON whose "session" is the owner's); otherwise
  it is FOREIGN too.
- A new session starts only when none is tracking (after END, a hold, or its executor's
  token gone). An id that was used once never starts again: its messages are dropped
  (FOREIGN), so an old session cannot be replayed.
- Hold (servo stops, the session ends for good) on: an invalid setpoint or gripper command
  of the owner (`hold_on_violation`), setpoints stopping for longer than
  `setpoint_timeout`, the executor's token gone (judged `end_grace_s` later so that an END
  delivered after the token's removal still ends cleanly), an explicit hold command of the
  owner (or session 0, an operator's stop), and a robot-reported stop.
"""

from __future__ import annotations

import collections
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from link import protocol as P

Clock = Callable[[], float]  #: returns [s] on a monotonic clock
END_GRACE_S = 0.004  #: [s] after the executor's token goes, wait this long for its END
DRAIN_ABOVE = 2  #: realtime: a queue longer than this that stands for DRAIN_AFTER periods
DRAIN_AFTER = 25  #: is drained (one extra setpoint per period), see take_realtime
HARD_BACKLOG_FACTOR = 20  #: realtime: a backlog beyond this * max_backlog is cut (take_realtime)
MAX_CLOSED = 100_000  #: session ids remembered as ended (replay protection)


@dataclass(frozen=True)
class Reading:
    """What a backend measures."""

    t: float  #: [s] robot clock
    q: np.ndarray  #: (6,) [rad]
    qd: np.ndarray  #: (6,) [rad/s]
    gripper_width: float  #: [m]
    gripper_flags: int = 0  #: P.GripperFlag bits
    robot_stop: bool = False  #: protective/emergency stop or driver error


class ArmBackend(Protocol):
    """What moves one arm. Called from the owner's loop thread only."""

    def read(self) -> Reading: ...

    def servo(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Apply a validated setpoint (6,) [rad], (6,) [rad/s]."""

    def hold(self) -> None:
        """Stop streaming and hold the current position."""

    def gripper(self, cmd: P.GripperCommand) -> None:
        """Start a validated gripper command; progress shows in Reading.gripper_flags."""


@dataclass
class Counters:
    received: int = 0  #: servo messages received
    dropped: int = 0  #: messages dropped (invalid, foreign or of an ended session)
    foreign: int = 0  #: of those, dropped as not the owner's (FOREIGN)
    ignored: int = 0  #: valid setpoints of the owner that came after its session ended
    applied: int = 0  #: setpoints applied
    superseded: int = 0  #: valid setpoints replaced by a newer one before they were applied
    holds: int = 0  #: holds (any cause, END included)
    dropped_by_fault: collections.Counter = field(default_factory=collections.Counter)


@dataclass(frozen=True)
class Applied:
    """One entry of the applied-setpoint log."""

    wall: float  #: [s] clock() when applied
    session: int
    seq: int
    q: np.ndarray  #: (6,) [rad] what went to the backend


def peek_servo_session(buf: bytes) -> int | None:
    """The session id a servo message claims, if its header is readable (else None)."""
    if len(buf) >= 8 and buf[0] == P.VERSION and buf[1] == P.MSG_SERVO:
        return int.from_bytes(buf[4:8], "little")
    return None


def peek_json_session(buf: bytes) -> int | None:
    """The "session" of a JSON message, if it parses to an object with an int session."""
    try:
        d = json.loads(buf)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        return None
    s = d.get("session") if isinstance(d, dict) else None
    return s if isinstance(s, int) and not isinstance(s, bool) else None


class ArmCore:
    """Session rules, validation, hold and the setpoint queue of one arm (no transport).

    Message handlers (`handle_*`) may run on any thread; `apply`, `check_timeout`,
    `service_gripper`, `publish` and the `take`/`next` methods on the owner's loop thread.
    """

    def __init__(
        self,
        arm: str,
        backend: ArmBackend,
        limits: P.Limits,
        setpoint_timeout: float = 0.1,
        gripper_stroke: float = 0.14,
        gripper_max_force: float = 100.0,
        on_setpoint=None,
        max_backlog: int = 0,
        clock: Clock = time.monotonic,
        hold_on_violation: bool = True,
        end_grace_s: float = END_GRACE_S,
        applied_log: int = 0,
        audit=None,
    ):
        """setpoint_timeout: [s] without setpoints after which a tracking arm holds.
        on_setpoint: called (no arguments) from the message thread when a setpoint was queued.
        max_backlog: realtime policy, see `take_realtime`. applied_log: keep the last this
        many applied setpoints in `applied` (0: none). audit: called (kind, peer, why) for
        every dropped message ("foreign", "invalid") and every hold ("hold"; "end" for an
        END), under the arm's lock: it must not block (link.audit.AuditLog.record)."""
        self.arm, self.backend, self.limits = arm, backend, limits
        self.setpoint_timeout = setpoint_timeout
        self.max_backlog = max_backlog
        self.clock = clock
        self.hold_on_violation = hold_on_violation
        self.end_grace_s = end_grace_s
        self._stroke, self._max_force = gripper_stroke, gripper_max_force
        self._on_setpoint = on_setpoint
        self._lock = threading.Lock()
        self._pending: collections.deque[P.Servo] = collections.deque()
        self._drain_ref: tuple[int, np.ndarray] | None = None  # (session, q) last taken
        self._rt_tick = self._rt_low = 0  # take_realtime calls; the last with a short queue
        self._gripper_cmds: collections.deque[P.GripperCommand] = collections.deque()
        self.counters = Counters()
        self.mode = P.Mode.IDLE
        self.faults = 0  #: Fault bits of the current (or last) session
        self.foreign_faults = 0  #: Fault bits of dropped foreign messages since it started
        self.session_id: int | None = None
        self._closed_sessions: set[int] = set()
        self._closed_order: collections.deque[int] = collections.deque()
        self._last_seq: int | None = None  # last accepted (validated) setpoint
        self._last_t: float | None = None
        self._last_q: np.ndarray | None = None
        now = clock()
        self._last_rx = now
        self._last_check = now
        self._lost_at: float | None = None  # executor token gone while tracking, not judged
        self.applied_seq, self.applied_t = 0, 0.0
        self.gripper_cmd_id = 0
        self._last_gripper: tuple[int | None, int] = (None, 0)  #: (session, id) last accepted
        self._state_seq = 0
        self.executor_alive = False
        self._q_meas = backend.read().q.copy()
        self.last_error = ""
        self.last_foreign = ""
        self.hold_reasons: list[tuple[float, str]] = []  #: (clock(), why) of every hold
        self._hold_requested = False
        self._hold_why = ""
        self.session_start = 0.0  #: [s] clock() when the current session started
        self.applied: collections.deque[Applied] = collections.deque(maxlen=applied_log or None)
        self._log_applied = applied_log > 0
        self.last_state: bytes = b""  #: the last encoded state (also sent by `emit`)
        self._audit = audit
        self._claimed: int | None = None  # the session the message being handled claims

    # --- message handlers (any thread) ------------------------------------------------------
    def _owner(self) -> int | None:
        return self.session_id if self.mode == P.Mode.TRACKING else None

    def _drop_foreign(self, fault: P.Fault, why: str) -> None:
        c = self.counters
        c.dropped += 1
        c.foreign += 1
        c.dropped_by_fault[P.Fault.FOREIGN.name] += 1
        if fault and fault != P.Fault.FOREIGN:
            c.dropped_by_fault[fault.name] += 1
        self.foreign_faults |= int(P.Fault.FOREIGN | fault)
        self.last_foreign = why
        if self._audit is not None:
            who = "?" if self._claimed is None else f"session {self._claimed}"
            self._audit("foreign", who, why)

    def _drop_owner(self, err: P.ProtocolError) -> None:
        """An invalid message of the owner: dropped, latched, and (by default) a hold."""
        c = self.counters
        c.dropped += 1
        c.dropped_by_fault[err.fault.name] += 1
        self.faults |= int(err.fault)
        self.last_error = str(err)
        if self._audit is not None:
            self._audit("invalid", f"session {self.session_id}", str(err))
        if self.hold_on_violation and self.mode == P.Mode.TRACKING:
            self._hold_why = f"violation ({err})"
            self._hold_locked(P.Fault(0))

    def handle_servo(self, buf: bytes, now: float | None = None) -> bool:
        """One servo message; True when it was queued for the loop."""
        now = self.clock() if now is None else now
        with self._lock:
            queued = self._servo_locked(buf, now)
        if queued and self._on_setpoint is not None:
            self._on_setpoint()
        return queued

    def _servo_locked(self, buf: bytes, now: float) -> bool:
        self.counters.received += 1
        self._claimed = peek_servo_session(buf)
        owner = self._owner()
        try:
            sp = P.decode_servo(buf)
        except P.ProtocolError as e:
            if owner is not None and peek_servo_session(buf) == owner:
                self._drop_owner(e)
            else:
                self._drop_foreign(e.fault, f"{e} (not the owner's)")
            return False
        if owner is not None and sp.session != owner:
            self._drop_foreign(P.Fault.FOREIGN, f"servo of session {sp.session} while {owner}")
            return False
        if owner is None:
            if sp.session == self.session_id or sp.session in self._closed_sessions:
                if sp.session == self.session_id:
                    self.counters.ignored += 1  # the owner's stragglers after its hold/END
                else:
                    self._drop_foreign(P.Fault.FOREIGN, f"servo of ended session {sp.session}")
                return False
            if sp.session == 0:
                self._drop_foreign(P.Fault.FOREIGN, "servo of session 0")
                return False
            self._start_session(sp.session, now)
        q_prev = self._q_meas if self._last_q is None else self._last_q
        try:
            P.check_setpoint(sp, self.limits, q_prev, self._last_t, self._last_seq)
        except P.ProtocolError as e:
            self._drop_owner(e)
            return False
        self._last_seq, self._last_t, self._last_q = sp.seq, sp.t, sp.q
        self._last_rx = now
        self._pending.append(sp)
        return True

    def _close_session(self, sid: int) -> None:
        if sid in self._closed_sessions:
            return
        self._closed_sessions.add(sid)
        self._closed_order.append(sid)
        if len(self._closed_order) > MAX_CLOSED:
            self._closed_sessions.discard(self._closed_order.popleft())

    def _start_session(self, sid: int, now: float) -> None:
        if self.session_id is not None:
            self._close_session(self.session_id)
        self.session_id = sid
        self.mode = P.Mode.TRACKING
        self.faults = 0
        self.foreign_faults = 0
        self._last_seq = self._last_t = self._last_q = None
        self._lost_at = None
        self._pending.clear()
        self._last_rx = self.session_start = now

    def handle_gripper(self, buf: bytes, now: float | None = None) -> bool:
        """One gripper command; True when it was queued."""
        with self._lock:
            owner = self._owner()
            self._claimed = peek_json_session(buf)
            try:
                c = P.decode_gripper(buf, self._stroke, self._max_force)
            except P.ProtocolError as e:
                if owner is not None and peek_json_session(buf) == owner:
                    self._drop_owner(e)
                else:
                    self._drop_foreign(e.fault, f"{e} (not the owner's)")
                return False
            if owner is not None and c.session != owner:
                self._drop_foreign(P.Fault.FOREIGN, f"gripper of session {c.session}")
                return False
            if (
                owner is None
                and c.session != self.session_id
                and c.session in self._closed_sessions
            ):
                self._drop_foreign(P.Fault.FOREIGN, f"gripper of ended session {c.session}")
                return False
            # ids count per session: stale only against the last accepted id of the same session
            # (a second executor starts at 1 again; its command may arrive before its first
            # setpoint starts the session, so nothing is reset at the session's start)
            last_session, last_id = self._last_gripper
            if c.session == last_session and c.cmd_id <= last_id:
                self._drop_owner(
                    P.ProtocolError(P.Fault.BAD_GRIPPER, f"gripper: stale id {c.cmd_id}")
                )
                return False
            self._last_gripper = (c.session, c.cmd_id)
            self._gripper_cmds.append(c)
            return True

    def handle_hold(self, buf: bytes, now: float | None = None) -> bool:
        """An explicit hold command; True when it held the owner's session."""
        with self._lock:
            self._claimed = peek_json_session(buf)
            try:
                sid, reason = P.decode_hold(buf)
            except P.ProtocolError as e:
                self._drop_foreign(e.fault, str(e))
                return False
            owner = self._owner()
            if owner is None:
                return False
            if sid not in (0, owner):
                self._drop_foreign(P.Fault.FOREIGN, f"hold of session {sid} while {owner}")
                return False
            self._hold_why = f"hold command ({reason})" if reason else "hold command"
            self._hold_locked(P.Fault.HOLD_COMMAND)
            return True

    def handle_executor(self, alive: bool, now: float | None = None) -> None:
        """The executor's liveliness token appeared (True) or vanished (False)."""
        now = self.clock() if now is None else now
        with self._lock:
            self.executor_alive = alive
            if alive:
                self._lost_at = None
            elif self.mode == P.Mode.TRACKING:
                self._lost_at = now  # judged after end_grace_s (see _judge_loss_locked)
                if self.end_grace_s <= 0:
                    self._judge_loss_locked(now)

    # --- decisions --------------------------------------------------------------------------
    def _judge_loss_locked(self, now: float) -> None:
        """The executor's END may come after its token's removal: apply it (a clean end);
        without it after end_grace_s the loss is a hold. Until then nothing new applies."""
        if self._lost_at is None:
            return
        ends = [sp for sp in self._pending if sp.flags & P.SERVO_END]
        self._pending.clear()
        if ends or self.mode != P.Mode.TRACKING:
            self._pending.extend(ends[-1:])
            self._lost_at = None
        elif now - self._lost_at >= self.end_grace_s:
            self._lost_at = None
            self._hold_locked(P.Fault.EXECUTOR_LOST)

    def _hold_locked(self, fault: P.Fault) -> None:
        why = self._hold_why or (fault.name if fault else "end of session")
        self._hold_why = ""
        self.hold_reasons.append((self.clock(), why))
        del self.hold_reasons[:-100]
        if self._audit is not None:
            kind = "end" if why == "end of session" else "hold"
            self._audit(kind, f"session {self.session_id}", why)
        self.counters.holds += 1
        self.faults |= int(fault)
        self.mode = P.Mode.HOLD
        self._pending.clear()
        self._lost_at = None
        if self.session_id is not None:
            self._close_session(self.session_id)
        self._hold_requested = True

    @property
    def tracking(self) -> bool:
        return self.mode == P.Mode.TRACKING

    def has_pending(self) -> bool:
        return bool(self._pending)

    def next_setpoint(self, now: float | None = None) -> P.Servo | None:
        """The oldest queued setpoint (lockstep: one per step)."""
        now = self.clock() if now is None else now
        with self._lock:
            self._judge_loss_locked(now)
            return self._pending.popleft() if self._pending else None

    def latest_setpoint(self, now: float | None = None) -> P.Servo | None:
        """The newest queued setpoint; older ones are superseded (realtime)."""
        now = self.clock() if now is None else now
        with self._lock:
            self._judge_loss_locked(now)
            if not self._pending:
                return None
            self.counters.superseded += len(self._pending) - 1
            sp = self._pending[-1]
            self._pending.clear()
            return sp

    def take_realtime(self, now: float | None = None) -> P.Servo | None:
        """The setpoint for this realtime period: the newest one (max_backlog 0, what a robot
        controller does), or a backlog drained in order (a simulation or a bridge that catches
        up after a scheduling hiccup applies the queued setpoints nearly in order).

        Draining skips queued setpoints: one extra per period once more than DRAIN_ABOVE have
        waited at DRAIN_AFTER periods in a row, this one included (a standing backlog, not a
        passing burst: a burst after the executor stalled is applied in order, and the queue
        it leaves is a jitter buffer for the next stall), and at once down to max_backlog when
        more wait. A skip is taken only while the step from the last applied setpoint to the
        one taken stays within `Limits.period_step` (what a servo can follow and what the
        bridge clamps to), so every applied setpoint is one the executor sent and none needs
        clamping; a fast motion drains more slowly. Beyond HARD_BACKLOG_FACTOR *
        max_backlog (a long stall) the backlog is cut to that regardless, and the jump is left
        to the robot side's clamp."""
        if self.max_backlog <= 0:
            return self.latest_setpoint(now)
        now = self.clock() if now is None else now
        with self._lock:
            self._judge_loss_locked(now)
            pend = self._pending
            n = len(pend)
            self._rt_tick += 1
            if n <= DRAIN_ABOVE:
                self._rt_low = self._rt_tick
            if n == 0:
                return None
            standing = self._rt_tick - self._rt_low >= DRAIN_AFTER  # not a passing burst
            want = max(n - self.max_backlog, 1 if standing else 0)
            n_skip = 0
            if want:
                ref = self._drain_ref
                # from the last setpoint taken in this session, else from the measured q
                q_ref = ref[1] if ref is not None and ref[0] == pend[0].session else self._q_meas
                reach = self.limits.period_step()
                for k in range(1, want + 1):  # pend[k] would be applied after skipping k
                    if np.any(np.abs(pend[k].q - q_ref) > reach):
                        break
                    n_skip = k
            n_skip = max(n_skip, n - HARD_BACKLOG_FACTOR * self.max_backlog)
            for _ in range(n_skip):
                pend.popleft()
                self.counters.superseded += 1
            sp = pend.popleft()
            self._drain_ref = (sp.session, sp.q)
            return sp

    def apply(self, sp: P.Servo) -> None:
        if self.mode != P.Mode.TRACKING:
            return
        self.backend.servo(sp.q, sp.qd)
        self.applied_seq, self.applied_t = sp.seq, sp.t
        self.counters.applied += 1
        if self._log_applied:
            self.applied.append(Applied(self.clock(), self.session_id or 0, sp.seq, sp.q.copy()))
        if sp.flags & P.SERVO_END:  # the executor's last setpoint: hold there, no fault
            with self._lock:
                self._hold_locked(P.Fault(0))
                self.mode = P.Mode.IDLE

    def check_timeout(self, now: float | None = None) -> bool:
        """Hold when setpoints stopped for longer than setpoint_timeout, or the executor's
        loss was judged; calls backend.hold() once per hold. Returns True when it did."""
        now = self.clock() if now is None else now
        with self._lock:
            if now - self._last_check > 0.5 * self.setpoint_timeout:
                # this loop itself was stalled (a busy machine): not the executor's fault;
                # give queued messages the chance to arrive before judging
                self._last_rx = max(self._last_rx, now - 0.5 * self.setpoint_timeout)
            self._last_check = now
            self._judge_loss_locked(now)
            if self.mode == P.Mode.TRACKING and now - self._last_rx > self.setpoint_timeout:
                self._hold_locked(P.Fault.SETPOINT_TIMEOUT)
            hold, self._hold_requested = self._hold_requested, False
        if hold:
            self.backend.hold()
        return hold

    def service_gripper(self) -> None:
        """Start queued gripper commands whose at_seq has been applied (in order)."""
        while True:
            with self._lock:
                if not self._gripper_cmds:
                    return
                c = self._gripper_cmds[0]
                if c.at_seq > self.applied_seq and c.session == self.session_id and self.tracking:
                    return  # waits for its setpoint (lockstep: a deterministic step)
                self._gripper_cmds.popleft()
                self.gripper_cmd_id = c.cmd_id
            self.backend.gripper(c)

    def observe(self, r: Reading) -> None:
        """A robot-reported stop puts the arm in FAULT (before anything else is applied)."""
        self._q_meas = r.q
        if r.robot_stop and self.mode != P.Mode.FAULT:
            with self._lock:
                why = getattr(self.backend, "stop_reason", "")
                self._hold_why = f"robot stop ({why})" if why else "robot stop"
                self._hold_locked(P.Fault.ROBOT_STOP)
                self.mode = P.Mode.FAULT

    def state(self, r: Reading) -> P.State:
        c = self.counters
        return P.State(
            t=r.t,
            q=r.q,
            qd=r.qd,
            gripper_width=r.gripper_width,
            mode=self.mode,
            faults=self.faults,
            state_seq=self._state_seq,
            applied_seq=self.applied_seq,
            applied_t=self.applied_t,
            gripper_flags=r.gripper_flags,
            gripper_cmd_id=self.gripper_cmd_id,
            dropped=c.dropped,
            received=c.received,
            session=self.session_id or 0,
            foreign_faults=self.foreign_faults,
        )

    def publish(self, r: Reading | None = None) -> Reading:
        """Publish the state (reads the backend unless given a reading)."""
        r = self.backend.read() if r is None else r
        self.observe(r)
        self._state_seq += 1
        self.last_state = P.encode_state(self.state(r))
        self.emit(self.last_state)
        return r

    def emit(self, buf: bytes) -> None:
        """Send an encoded state (ArmServer: on Zenoh; here: kept in last_state only)."""

    def tick_realtime(self, now: float | None = None) -> None:
        """One realtime period before the backend advances: apply this period's setpoint."""
        sp = self.take_realtime(now)
        if sp is not None:
            self.apply(sp)
        self.check_timeout(now)
        self.service_gripper()
