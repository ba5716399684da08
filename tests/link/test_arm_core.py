"""The robot side's rules (link.arm_core) on a fake clock: exact timeouts, holds, session
ownership and validation, with exact dropped counts. No Zenoh, no wall clock."""

import struct

import numpy as np
import pytest

from link import protocol as P
from link.arm_core import DRAIN_ABOVE, DRAIN_AFTER, HARD_BACKLOG_FACTOR, ArmCore
from tests.mocks.fake_arm import HOME

DT = 0.001953125  # 1/512 s: exact in binary, so times add up without rounding
TIMEOUT = 0.0625  # 32 * DT
S1, S2 = 11, 22


def make(arm, clock, **kw):
    kw.setdefault("setpoint_timeout", TIMEOUT)
    return ArmCore("left", arm, P.ur12e_limits(), clock=clock, **kw)


def servo(seq, q=None, session=S1, t=None, flags=0, dq=0.0):
    q = HOME.copy() if q is None else np.asarray(q, float)
    q = q + np.r_[dq * seq, np.zeros(5)]
    t = seq * 0.002 if t is None else t
    return P.encode_servo(P.Servo(session, seq, t, q, np.zeros(6), flags))


def stream(core, clock, n, seq0=1, session=S1, step=True):
    """n valid setpoints, one per DT, each applied by a realtime tick."""
    for seq in range(seq0, seq0 + n):
        assert core.handle_servo(servo(seq, session=session, dq=1e-4))
        if step:
            core.tick_realtime()
        clock.advance(DT)


# --- timeout ---------------------------------------------------------------------------------
def test_setpoint_timeout_holds_exactly_after_the_limit_not_before(arm, clock):
    core = make(arm, clock)
    stream(core, clock, 5)
    t_last = clock.t - DT  # the last setpoint arrived one DT ago
    while clock.t < t_last + TIMEOUT:  # checks every DT up to the limit itself
        assert not core.check_timeout(), f"held {clock.t - t_last:.6f} s after the last"
        clock.advance(DT)
    assert clock.t == t_last + TIMEOUT
    assert not core.check_timeout() and core.mode == P.Mode.TRACKING  # exactly at the limit
    clock.advance(DT)
    assert core.check_timeout()  # one tick past it
    assert core.mode == P.Mode.HOLD and core.faults == P.Fault.SETPOINT_TIMEOUT
    assert arm.kinds().count("hold") == 1
    assert not core.check_timeout()  # backend.hold() once per hold


def test_a_stalled_loop_is_not_blamed_on_the_executor(arm, clock):
    core = make(arm, clock)
    stream(core, clock, 3)
    clock.advance(3 * TIMEOUT)  # this loop did not run for 3 timeouts
    assert not core.check_timeout() and core.tracking  # judged afresh: half a timeout of grace
    clock.advance(0.5 * TIMEOUT)
    assert not core.check_timeout()
    clock.advance(DT)
    assert core.check_timeout() and core.faults & P.Fault.SETPOINT_TIMEOUT


# --- executor token --------------------------------------------------------------------------
def test_executor_token_loss_holds_after_the_end_grace_and_applies_nothing_meanwhile(arm, clock):
    core = make(arm, clock, end_grace_s=4 * DT)
    core.handle_executor(True)
    stream(core, clock, 10)
    n_servo = len(arm.servoed())
    core.handle_executor(False)
    for k in range(4):
        core.handle_servo(servo(11 + k, dq=1e-4))  # still streaming: never applied
        core.tick_realtime()
        assert core.tracking, f"held {k} ticks after the loss, before the grace"
        clock.advance(DT)
    core.tick_realtime()
    assert core.mode == P.Mode.HOLD and core.faults == P.Fault.EXECUTOR_LOST
    assert len(arm.servoed()) == n_servo and arm.kinds()[-1] == "hold"
    assert core.hold_reasons[-1][1] == "EXECUTOR_LOST"


def test_an_end_delivered_after_the_token_loss_ends_cleanly(arm, clock):
    core = make(arm, clock, end_grace_s=4 * DT)
    stream(core, clock, 10)
    core.handle_executor(False)
    clock.advance(DT)
    core.handle_servo(servo(11, flags=P.SERVO_END, dq=1e-4))
    core.tick_realtime()
    assert core.mode == P.Mode.IDLE and core.faults == 0 and core.applied_seq == 11


def test_without_grace_the_token_loss_holds_at_once(arm, clock):
    core = make(arm, clock, end_grace_s=0.0)
    stream(core, clock, 3)
    core.handle_executor(False)
    assert core.mode == P.Mode.HOLD and core.faults == P.Fault.EXECUTOR_LOST


# --- sessions and ownership ------------------------------------------------------------------
def test_a_foreign_session_is_dropped_counted_and_never_faults_the_owner(arm, clock):
    core = make(arm, clock)
    stream(core, clock, 5)
    for seq in range(1, 8):  # a second executor tries to take over
        assert not core.handle_servo(servo(seq, session=S2))
    assert not core.handle_gripper(P.encode_gripper(P.GripperCommand(1, True, session=S2)))
    bad = bytearray(servo(6, session=S2))
    struct.pack_into("<d", bad, 40, float("nan"))  # a NaN joint from the foreign session
    assert not core.handle_servo(bytes(bad))
    assert not core.handle_servo(b"\x00" * 7)  # garbage: not attributable to the owner
    c = core.counters
    assert (c.dropped, c.foreign) == (10, 10)
    assert core.faults == 0 and core.tracking and core.session_id == S1
    assert core.foreign_faults == P.Fault.FOREIGN | P.Fault.NOT_FINITE | P.Fault.BAD_SIZE
    assert c.dropped_by_fault["FOREIGN"] == 10 and c.dropped_by_fault["NOT_FINITE"] == 1
    stream(core, clock, 5, seq0=6)  # the owner goes on undisturbed
    assert core.applied_seq == 10 and arm.kinds().count("gripper") == 0
    core.publish()
    state = P.decode_state(core.last_state)
    assert state.faults == 0 and state.foreign_faults == core.foreign_faults
    assert state.dropped == 10 and state.session == S1


def test_a_new_session_starts_only_after_end_and_an_ended_id_never_again(arm, clock):
    core = make(arm, clock)
    stream(core, clock, 3)
    core.handle_servo(servo(4, flags=P.SERVO_END, dq=1e-4))
    core.tick_realtime()
    assert core.mode == P.Mode.IDLE
    assert not core.handle_servo(servo(5, dq=1e-4))  # the ended session's stragglers: ignored
    assert core.counters.ignored == 1 and core.counters.dropped == 0
    stream(core, clock, 3, session=S2)  # a new id starts a new session
    assert core.session_id == S2 and core.tracking
    assert not core.handle_servo(servo(1, session=S1))  # replaying S1 while S2 tracks
    assert core.handle_hold(P.encode_hold(S2, "test"))
    assert core.mode == P.Mode.HOLD and core.faults == P.Fault.HOLD_COMMAND
    assert not core.handle_servo(servo(1, session=S1))  # S1 ended: it cannot be replayed
    assert core.session_id == S2 and not core.tracking
    assert core.counters.foreign == 2
    stream(core, clock, 2, session=33)  # a fresh id after the hold
    assert core.session_id == 33 and core.tracking and core.faults == 0


def test_session_zero_never_starts(arm, clock):
    core = make(arm, clock)
    assert not core.handle_servo(servo(1, session=0))
    assert core.mode == P.Mode.IDLE and core.counters.foreign == 1


@pytest.mark.parametrize("off, ok", [(0.02 - 1e-6, True), (0.02 + 1e-6, False)])
def test_start_tolerance_against_the_measured_q(arm, clock, off, ok):
    core = make(arm, clock)
    q = HOME.copy()
    q[2] += off
    assert core.handle_servo(servo(1, q=q)) is ok
    if ok:
        assert core.tracking and core.counters.dropped == 0
    else:  # the session started and ended on its first setpoint
        assert core.mode == P.Mode.HOLD and core.faults == P.Fault.STEP_TOO_BIG
        assert core.counters.dropped == 1 and core.session_id == S1


def test_hold_commands_of_others_are_foreign(arm, clock):
    core = make(arm, clock)
    stream(core, clock, 3)
    assert not core.handle_hold(P.encode_hold(S2))
    assert not core.handle_hold(b"{not json")
    assert core.tracking and core.counters.foreign == 2
    assert core.handle_hold(P.encode_hold(0, "operator"))  # session 0: any session
    assert core.mode == P.Mode.HOLD and "operator" in core.hold_reasons[-1][1]


# --- validation ------------------------------------------------------------------------------
def _mangle_nan(b):
    b = bytearray(b)
    struct.pack_into("<d", b, 32 + 8, float("nan"))
    return bytes(b)


def _mangle_inf_t(b):
    b = bytearray(b)
    struct.pack_into("<d", b, 16, float("inf"))
    return bytes(b)


def _q(j, x):
    q = HOME + np.r_[4e-4, np.zeros(5)]
    q[j] = x
    return q


BAD = {
    "BAD_SIZE": lambda: servo(4)[:-8],
    "BAD_SIZE_LONG": lambda: servo(4) + b"\x00",
    "NOT_FINITE": lambda: _mangle_nan(servo(4)),
    "NOT_FINITE_T": lambda: _mangle_inf_t(servo(4)),
    "JOINT_LIMIT": lambda: servo(4, q=_q(2, 3.2)),
    "STEP_TOO_BIG": lambda: servo(4, q=_q(0, HOME[0] + 0.05)),
    "SEQ_ORDER": lambda: servo(3, dq=1e-4),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_an_invalid_setpoint_of_the_owner_is_dropped_counted_and_holds(arm, clock, name):
    core = make(arm, clock)
    stream(core, clock, 3)
    assert not core.handle_servo(BAD[name]())
    fault = P.Fault[name.removesuffix("_LONG").removesuffix("_T")]
    assert core.counters.dropped == 1 and core.counters.foreign == 0
    assert core.faults == fault and core.mode == P.Mode.HOLD
    core.tick_realtime()
    assert arm.kinds()[-1] == "hold" and core.applied_seq == 3
    assert core.hold_reasons[-1][1].startswith("violation")


def test_wrong_version_or_type_is_never_the_owners(arm, clock):
    """Without a readable header the session field cannot be trusted: FOREIGN."""
    core = make(arm, clock)
    stream(core, clock, 3)
    core.handle_servo(bytes([9]) + servo(4)[1:])
    core.handle_servo(servo(4)[:1] + bytes([P.MSG_STATE]) + servo(4)[2:])
    assert core.tracking and core.faults == 0 and core.counters.foreign == 2
    assert core.foreign_faults == P.Fault.FOREIGN | P.Fault.BAD_VERSION | P.Fault.BAD_TYPE


def test_without_hold_on_violation_faults_accumulate(arm, clock):
    core = make(arm, clock, hold_on_violation=False)
    stream(core, clock, 3)
    for name in ("BAD_SIZE", "NOT_FINITE", "JOINT_LIMIT", "STEP_TOO_BIG", "SEQ_ORDER"):
        core.handle_servo(BAD[name]())
    assert core.tracking and core.counters.dropped == 5
    want = P.Fault.BAD_SIZE | P.Fault.NOT_FINITE | P.Fault.JOINT_LIMIT
    assert core.faults == want | P.Fault.STEP_TOO_BIG | P.Fault.SEQ_ORDER
    assert core.applied_seq == 3


def test_step_check_uses_the_published_speed_limits(arm, clock):
    """1.5 x vmax x 2 ms + 0.1 mrad is the most a joint may move per 2 ms setpoint."""
    lim = P.ur12e_limits()
    for j, ok in ((0, True), (0, False), (5, True), (5, False)):
        core = make(arm, clock)
        stream(core, clock, 1)
        q = HOME + np.r_[1e-4, np.zeros(5)]
        allowed = 1.5 * lim.vmax[j] * 0.002 + 1e-4
        q[j] += allowed * (0.999 if ok else 1.001)
        assert core.handle_servo(servo(2, q=q)) is ok, (j, ok)
        arm.q = HOME.copy()


def test_gripper_rules(arm, clock):
    core = make(arm, clock)
    stream(core, clock, 2)
    g = lambda i, at=0, s=S1: P.encode_gripper(P.GripperCommand(i, True, session=s, at_seq=at))  # noqa: E731
    assert core.handle_gripper(g(1, at=5))
    core.service_gripper()
    assert "gripper" not in arm.kinds()  # waits for setpoint 5
    stream(core, clock, 3, seq0=3)
    assert arm.kinds().count("gripper") == 1
    assert not core.handle_gripper(b'{"v": 1, "id": 2, "cmd": "open", "width": 7}')  # no session
    assert core.tracking and core.counters.foreign == 1
    bad = b'{"v": 1, "id": 2, "cmd": "open", "width": 7, "session": %d}' % S1
    assert not core.handle_gripper(bad)  # the owner's invalid command: a hold
    assert core.mode == P.Mode.HOLD and core.faults == P.Fault.BAD_GRIPPER


def test_gripper_ids_count_per_session(arm, clock):
    """A second executor (a new session after END) starts its gripper ids at 1 again."""
    core = make(arm, clock)
    g = lambda i, s: P.encode_gripper(P.GripperCommand(i, True, session=s))  # noqa: E731
    stream(core, clock, 2)
    assert core.handle_gripper(g(1, S1)) and core.handle_gripper(g(2, S1))
    core.service_gripper()
    assert core.gripper_cmd_id == 2
    assert core.handle_servo(servo(3, flags=P.SERVO_END))
    core.tick_realtime()
    clock.advance(DT)
    stream(core, clock, 2, session=S2)
    assert core.session_id == S2 and core.tracking
    assert core.handle_gripper(g(1, S2))  # not "stale"
    core.service_gripper()
    assert core.gripper_cmd_id == 1 and core.faults == 0


def test_a_robot_stop_is_a_fault_hold(arm, clock):
    core = make(arm, clock)
    stream(core, clock, 2)
    arm.robot_stop = True
    core.publish()
    assert core.mode == P.Mode.FAULT and core.faults & P.Fault.ROBOT_STOP
    core.check_timeout()
    assert arm.kinds()[-1] == "hold"


def test_applied_log_keeps_what_went_to_the_backend(arm, clock):
    core = make(arm, clock, applied_log=3)
    stream(core, clock, 5)
    assert [a.seq for a in core.applied] == [3, 4, 5]
    assert all(a.session == S1 for a in core.applied)
    np.testing.assert_array_equal(core.applied[-1].q, arm.servoed()[-1])


def _queue(core, seqs, dq):
    for seq in seqs:
        assert core.handle_servo(servo(seq, dq=dq))


def test_realtime_backlog_policy_exact_superseded_counts(arm, clock):
    """max_backlog 25: a backlog beyond 25 is cut to 25 at once; a shorter one is applied in
    order until more than DRAIN_ABOVE have waited for DRAIN_AFTER periods, then one extra is
    skipped per period down to DRAIN_ABOVE; newest-only (max_backlog 0) supersedes all but one."""
    core = make(arm, clock, max_backlog=25)
    _queue(core, range(1, 31), 1e-5)  # 30 queued after a hiccup
    assert core.take_realtime().seq == 6 and core.counters.superseded == 5
    # the 24 left are applied in order, one per period: the backlog shrinks by itself and
    # never stands above DRAIN_ABOVE for DRAIN_AFTER periods
    seqs = [core.take_realtime().seq for _ in range(24)]
    assert seqs == list(range(7, 31)) and core.counters.superseded == 5
    # a standing backlog: the executor keeps sending one per period while 5 wait
    core = make(arm, clock, max_backlog=25)
    _queue(core, range(1, 6), 1e-5)
    nxt, got = 6, []
    for _ in range(DRAIN_AFTER + 10):
        _queue(core, [nxt], 1e-5)
        nxt += 1
        got.append(core.take_realtime().seq)
    # in order until 6 have waited at DRAIN_AFTER takes in a row, then one extra skipped per
    # period until at most DRAIN_ABOVE wait at a take: 6, 5, 4, 3 (four skips), then 2
    assert got[: DRAIN_AFTER - 1] == list(range(1, DRAIN_AFTER))
    assert list(np.diff(got[DRAIN_AFTER - 2 : DRAIN_AFTER + 3])) == [2, 2, 2, 2]
    assert np.all(np.diff(got[DRAIN_AFTER + 2 :]) == 1)
    assert core.counters.superseded == 4 and len(core._pending) == DRAIN_ABOVE - 1
    newest = make(arm, clock, max_backlog=0)
    for seq in range(1, 11):
        newest.handle_servo(servo(seq, session=S2, dq=1e-5))
    assert newest.take_realtime().seq == 10 and newest.counters.superseded == 9


def test_realtime_drain_never_steps_faster_than_the_speed_limit(arm, clock):
    """A fast motion (each setpoint 0.6 * vmax * period from the last on joint 0) is drained
    without a step beyond vmax * period: a skip would make it 1.2 *, so none is taken, even
    for a cut beyond max_backlog; beyond HARD_BACKLOG_FACTOR * max_backlog it is cut anyway."""
    lim = P.ur12e_limits()
    fast = 0.6 * lim.vmax[0] * lim.period
    core = make(arm, clock, max_backlog=25)
    _queue(core, range(1, 41), fast)  # 40 queued: 15 beyond max_backlog
    got = [core.take_realtime().seq for _ in range(40)]
    assert got == list(range(1, 41)) and core.counters.superseded == 0
    slow = make(arm, clock, max_backlog=25)  # the same backlog moving slowly: cut at once
    _queue(slow, range(1, 41), 0.03 * lim.vmax[0] * lim.period)
    assert slow.take_realtime().seq == 16 and slow.counters.superseded == 15
    hard = make(arm, clock, max_backlog=2)
    _queue(hard, range(1, HARD_BACKLOG_FACTOR * 2 + 8), fast)  # 7 beyond the hard limit
    assert hard.take_realtime().seq == 8 and hard.counters.superseded == 7
