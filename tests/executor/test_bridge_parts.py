"""Bridge parts in-process: clamping on the ur_rtde fake (its call log fixture), the
Robotiq URCap client against the fake socket server, the drift-free period clock."""

import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from executor.bridges.gripper import NoGripper
from executor.bridges.robotiq import GripperError, RobotiqConfig, RobotiqGripper
from executor.bridges.server import BridgeArmServer, PeriodClock, serve
from executor.bridges.ur import ServoParams, UrArm
from link import protocol as P
from link.zenoh_cfg import open_session
from tests.mocks import fake_rtde
from tests.mocks.bridge_harness import RawClient, free_port, stream
from tests.mocks.fake_robotiq import FakeRobotiq
from tests.mocks.fake_rtde import rtde_call_log  # noqa: F401 (the reusable fixture)

HERE = Path(__file__).resolve().parent


@contextmanager
def served_arm(params: ServoParams):
    """The left arm's bridge server on the ur_rtde fake in this process, and a raw client:
    yields (arm, server, client)."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    session = open_session(listen=[ep])
    arm = UrArm("fake-ur", params, NoGripper(), rtde=fake_rtde)
    lim = P.ur12e_limits()
    info = P.Info("left", "fake", ["j"] * 6, lim, "realtime")
    server = BridgeArmServer(session, "left", arm, lim, info, setpoint_timeout=0.5)
    stop = threading.Event()
    loop = threading.Thread(target=serve, args=(server, None, stop), daemon=True)
    loop.start()
    c = RawClient([ep])
    try:
        yield arm, server, c
    finally:
        stop.set()
        loop.join(5)
        c.close()
        server.close()
        arm.close()
        session.close()


def test_a_setpoint_beyond_the_joint_speed_is_clamped_and_reported(rtde_call_log):  # noqa: F811
    lim = P.ur12e_limits()
    with served_arm(ServoParams(lookahead=0.05, gain=500)) as (arm, server, c):
        c.declare_executor()
        s0 = c.state("left")
        q0 = s0.q.copy()
        q, seq, _ = stream(c, "left", 7, q0, s0.t, 50)
        # 0.03 rad on the pan joint 10 periods later: within the codec's 1.5 vmax dt, but
        # beyond what the joint can do in one period (vmax * 2 ms = 4.2 mrad)
        jump = q0 + np.array([0.03, 0, 0, 0, 0, 0])
        t_jump = s0.t + (seq + 10) * 0.002
        c.servo("left", 7, seq + 10, t_jump, jump)
        for k in range(1, 40):
            c.servo("left", 7, seq + 10 + k, t_jump + k * 0.002, jump)
            time.sleep(0.002)
        assert c.wait(lambda: c.states["left"].faults & P.Fault.CLAMPED, 5.0)
        s = c.state("left")
        assert s.mode == P.Mode.TRACKING and s.faults == P.Fault.CLAMPED
    calls = rtde_call_log.of("servoJ")
    assert all(x.args[3:] == (0.002, 0.05, 500) for x in calls)
    pan = np.array([x.args[0][0] for x in calls])
    steps = np.abs(np.diff(pan))
    assert steps.max() <= lim.vmax[0] * 0.002 * (1 + 1e-6), steps.max()
    assert abs(pan[-1] - jump[0]) < 1e-12, "the clamped target did not catch up"
    assert server.clamped >= 6 and seq + 10 <= server.first_clamped_seq <= seq + 12


@pytest.fixture
def urcap():
    f = FakeRobotiq(object_pos=200)
    yield f
    f.close()


def _until(g, pred, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        w, f = g.status()
        if pred(f):
            return w, f
        time.sleep(0.005)
    raise AssertionError(f"gripper status {g.status()}")


def test_robotiq_activates_closes_on_the_object_and_opens_to_a_width(urcap):
    g = RobotiqGripper("127.0.0.1", urcap.port, RobotiqConfig(stroke=0.14, max_force=125.0))
    try:
        assert urcap.lines()[:3] == ["GET STA", "SET ACT 0", "SET ACT 1 GTO 1"]
        g.command(P.GripperCommand(1, True, force=62.5))
        assert g.status()[1] == P.GripperFlag.MOVING  # at once: never the old DONE
        w, f = _until(g, lambda f: f & P.GripperFlag.DONE)
        assert f == P.GripperFlag.DONE | P.GripperFlag.HELD
        assert w == pytest.approx(0.14 * (1 - 200 / 255))
        assert "SET POS 255 SPE 255 FOR 128 GTO 1" in urcap.lines("SET")
        g.command(P.GripperCommand(2, False, width=0.12))
        _until(g, lambda f: f & P.GripperFlag.MOVING)
        w, f = _until(g, lambda f: f & P.GripperFlag.DONE)
        assert f == P.GripperFlag.DONE and w == pytest.approx(0.14 * (1 - 36 / 255))
    finally:
        g.close()


def test_robotiq_close_on_nothing_is_done_without_held():
    urcap = FakeRobotiq(object_pos=None, active=True)
    g = RobotiqGripper("127.0.0.1", urcap.port)
    try:
        assert "SET ACT 1 GTO 1" not in urcap.lines()  # already active: left alone
        g.command(P.GripperCommand(1, True))
        w, f = _until(g, lambda f: f & P.GripperFlag.DONE)
        assert f == P.GripperFlag.DONE and w == pytest.approx(0.0)
    finally:
        g.close()
        urcap.close()


def test_robotiq_unreachable_is_one_clear_error():
    with pytest.raises(GripperError, match=r"cannot reach the Robotiq URCap at 127\.0\.0\.1:\d+"):
        RobotiqGripper("127.0.0.1", free_port())


class _Backend:
    def __init__(self, opaque=False):
        self.opaque = opaque

    def init_period(self):
        import datetime

        t = datetime.timedelta(seconds=time.monotonic())
        return object() if self.opaque else t

    def wait_period(self, t):
        if self.opaque:
            time.sleep(0.002)
            return
        left = t.total_seconds() + 0.002 - time.monotonic()
        if left > 0:
            time.sleep(left)


def test_period_clock_is_drift_free():
    clock = PeriodClock(_Backend())
    t0 = time.monotonic()
    for i in range(250):
        t = clock.start()
        if i % 50 == 0:
            time.sleep(0.006)  # a slow period: the schedule catches up, no drift
        clock.wait(t)
    rate = 250 / (time.monotonic() - t0)
    assert abs(rate - 500) < 25, rate
    # an opaque time point falls back to initPeriod per cycle
    clock = PeriodClock(_Backend(opaque=True))
    clock.wait(clock.start())


def test_precheck_of_a_host_that_never_answers_times_out_in_about_a_second():
    """A listener whose accept queue is full drops SYNs: like a robot that is not there."""
    import socket

    from executor.bridges.ur import ConnectError, precheck

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(0)
    port = srv.getsockname()[1]
    fillers = []
    try:
        t = time.monotonic()
        with pytest.raises(ConnectError, match="unreachable: no answer on RTDE port"):
            for _ in range(8):  # fill the queue; the first connect that blocks times out
                fillers.append(socket.create_connection(("127.0.0.1", port), timeout=0.5))
                precheck("127.0.0.1", port, timeout=0.5)
        assert time.monotonic() - t < 6.0
    finally:
        for s in fillers:
            s.close()
        srv.close()


def test_a_refused_servoj_is_a_robot_stop(rtde_call_log):  # noqa: F811
    """The program stopped on the pendant: servoJ returns False -> FAULT, no more servoJ."""
    with served_arm(ServoParams()) as (arm, server, c):
        c.declare_executor()
        s0 = c.state("left")
        q, seq, _ = stream(c, "left", 9, s0.q, s0.t, 30)
        arm.ctl.stopScript()  # what the pendant's stop button does to the control script
        stream(c, "left", 9, q, s0.t, 30, seq0=seq + 1)
        assert c.wait(lambda: c.states["left"].mode == P.Mode.FAULT, 5.0), c.states["left"]
        assert c.state("left").faults & P.Fault.ROBOT_STOP
    names = rtde_call_log.names()
    i_stop = names.index("stopScript")
    after = names[i_stop:]
    assert after.count("servoJ") == 1 and after.index("servoJ") < after.index("servoStop")
    assert "control script is not running" in server.holds[-1][1]
