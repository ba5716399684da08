"""One streamer: calibration's moves go through the executor's own stream
(executor.stream.Stream, the class `executor.run.execute` streams a plan with), with its
pacing and the limits of one ExecConfig: on the lockstep twin in this process
(executor.inprocess.InProcessLink, the same ArmCore rules and codec bytes as a served twin)
and on a realtime robot side on a fake clock (the Pacer's deadlines, the stale-state limit)."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from calibration.stream import DT, Streamer, StreamError
from executor.run import ExecConfig, _Stream
from executor.stream import Stream
from link import protocol as P
from link.robot_side import Pacer
from tests.mocks.fake_arm import FakeClock

ARMS = ("left", "right")


def _twin_link():
    from executor.inprocess import InProcessLink
    from twin.sim import Twin

    tw = Twin("cup")
    return tw, InProcessLink(tw)


def test_calibration_streams_through_the_executors_stream_on_the_lockstep_twin():
    tw, link = _twin_link()
    with Streamer(link) as st:
        assert type(st.stream) is Stream and issubclass(_Stream, Stream)  # the plan's stream
        assert st.lockstep and st.stream.pacer is None  # paced by the twin's applied seq
        assert st.cfg == ExecConfig()  # the executor's limits
        assert st.stream.stale_s == ExecConfig().stale_lockstep_s
        q0 = {a: st.q[a].copy() for a in ARMS}
        goal = {"left": q0["left"] + np.r_[0.1, -0.1, 0.1, 0.0, 0.0, 0.2]}
        st.move(goal, speed=0.8, amax=6.0)
        st.hold(0.1)
        k = st.k
        assert k == st.stream.k and st.stream.ages.n == k  # every setpoint checked once
        for a in ARMS:
            assert [r[0] for r in st.sent[a]] == list(range(1, k + 1))
            assert [r[1] for r in st.sent[a]] == [st.t0[a] + i * DT for i in range(1, k + 1)]
        np.testing.assert_array_equal(st.sent["left"][-1][2], goal["left"])
        np.testing.assert_array_equal(st.sent["right"][-1][2], q0["right"])  # held its q
        # the executor's tracking check ran on every state (the twin follows within 1 mrad)
        assert 0.0 < st.stream.max_err["left"] < 1e-3
    # the END (the executor's final hold): every arm idle, the left one at its goal
    assert all(c.mode == P.Mode.IDLE for c in link.cores.values())
    assert float(np.max(np.abs(tw.get_q("left") - goal["left"]))) < 1e-4


def test_limits_other_than_the_executors_are_an_exec_config_passed_by_the_caller():
    _, link = _twin_link()
    st = Streamer(link, ExecConfig(track_err_max=1e-4))
    try:
        q = st.q["left"] + np.r_[0.1, -0.1, 0.1, 0.0, 0.0, 0.2]
        msg = r"^tracking error of 'left' 0\.000 rad > 0\.0001 rad$"
        with pytest.raises(StreamError, match=msg):
            st.move({"left": q}, speed=0.8, amax=6.0)
    finally:
        st.end()
    assert all(c.mode == P.Mode.IDLE for c in link.cores.values())


class _RealtimeLink:
    """A realtime robot side on a fake clock: a setpoint is applied at once (its state
    arrives now) until `freeze_after` setpoints, then the robot goes silent. Records
    (clock, arm, seq, t, end) of every setpoint."""

    def __init__(self, clock: FakeClock, freeze_after: int | None = None):
        self.clock, self.freeze_after = clock, freeze_after
        self.prefix, self.session_id = "bicell", 7
        self.arms = {
            a: SimpleNamespace(arm=a, alive=False, state=None, state_wall=0.0, info=None)
            for a in ARMS
        }
        self.sent: list[tuple[float, str, int, float, bool]] = []
        self.declared = False

    def wait_ready(self, timeout: float) -> None:
        for i, L in enumerate(self.arms.values()):
            L.alive, L.state_wall = True, self.clock()
            L.state = P.State(t=5.0, q=np.full(6, 0.1 * i), qd=np.zeros(6), gripper_width=0.1)

    def query_info(self) -> None:
        for L in self.arms.values():
            L.info = SimpleNamespace(clock="realtime", limits=P.ur12e_limits())

    def declare_alive(self) -> None:
        self.declared = True

    def wait_for(self, pred, timeout: float) -> bool:  # nothing arrives while waiting
        return bool(pred())

    def send_servo(self, arm, seq, t, q, qd, end=False) -> None:
        self.sent.append((self.clock(), arm, seq, t, end))
        if self.freeze_after is not None and seq > self.freeze_after:
            return
        L = self.arms[arm]
        L.state = dataclasses.replace(
            L.state,
            q=np.array(q, float),
            applied_seq=seq,
            applied_t=t,
            session=self.session_id,
            mode=int(P.Mode.TRACKING),
        )
        L.state_wall = self.clock()


def test_realtime_the_stream_is_the_executors_pacer_on_the_injected_clock():
    c = FakeClock(100.0)
    link = _RealtimeLink(c)
    cfg = ExecConfig(rt_priority=False)
    with Streamer(link, cfg, clock=c, sleep=c.sleep) as st:
        assert not st.lockstep and isinstance(st.stream.pacer, Pacer)
        assert st.stream.pacer.clock is c and st.stream.stale_s == cfg.stale_s
        assert link.declared
        st.hold(0.02)
    sends = [r for r in link.sent if not r[4]]
    assert len(sends) == 2 * 10
    for i, (now, _, seq, t, _) in enumerate(sends):
        k = i // 2 + 1
        assert seq == k and now == 100.0 + k * DT and t == 5.0 + k * DT  # on the deadlines
    assert st.stream.lateness.values().tolist() == [0.0] * 10
    assert [r[1:] for r in link.sent if r[4]] == [(a, 11, 5.0 + 11 * DT, True) for a in ARMS]


def test_realtime_a_silent_robot_stops_calibration_at_the_executors_stale_limit():
    c = FakeClock(100.0)
    link = _RealtimeLink(c, freeze_after=5)
    with pytest.raises(StreamError, match=r"^state of 'left' is 52 ms old \(limit 50 ms\)$"):
        with Streamer(link, ExecConfig(rt_priority=False), clock=c, sleep=c.sleep) as st:
            st.hold(1.0)
    # the last state arrived with setpoint 5 (at 10 ms); judged before each next setpoint:
    # 26 periods later (62 ms) it is 52 ms old, so setpoint 31 never went out; then END
    assert max(r[2] for r in link.sent if not r[4]) == 30 and st.k == 30
    assert [r[2] for r in link.sent if r[4]] == [31, 31]
