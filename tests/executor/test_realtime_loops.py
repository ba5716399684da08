"""The realtime loops' pacing on a fake clock: the twin server's catch-up after a stall
(bounded batches, counted), and the executor's preallocated series and setpoint ring."""

import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from executor.run import RING, Series, SetpointRing
from link.robot_side import Pacer
from tests.mocks.fake_arm import FakeClock
from twin.server import CATCHUP_MAX, TwinServer

DT = 0.002


class _LoopStub:
    """What TwinServer._realtime_loop uses of the server: one period's work advances the
    fake clock by the next of `work` [s]; stops when the work list is used up."""

    def __init__(self, clock: FakeClock, work: list[float]):
        self.clock, self.work = clock, list(work)
        self.stop_event = threading.Event()
        self.rt_stats = {"periods": 0, "late_steps": 0, "batches": 0, "max_batch": 0}
        self.twin = SimpleNamespace(dt=DT)
        self.batches: list[tuple[float, int]] = []  # (clock at the batch's start, steps)

    def _realtime_period(self, n: int = 1) -> None:
        self.batches.append((self.clock.t, n))
        self.clock.advance(self.work.pop(0))
        if not self.work:
            self.stop_event.set()


def _run(work):
    c = FakeClock(0.0)
    stub = _LoopStub(c, work)
    pacer = Pacer(DT, clock=c, sleep=c.sleep, spin=lambda: None)
    TwinServer._realtime_loop(stub, pacer)
    return stub, pacer


def test_on_time_the_twin_steps_once_per_period_on_the_deadlines():
    stub, _ = _run([0.0004] * 20)
    assert [n for _, n in stub.batches] == [1] * 20
    assert [t for t, _ in stub.batches] == pytest.approx([k * DT for k in range(20)])
    assert stub.rt_stats["late_steps"] == 0 and stub.rt_stats["batches"] == 0


def test_after_a_stall_the_missed_steps_run_back_to_back_in_bounded_batches():
    # 3 periods on time, then a 31 ms stall (a busy machine), then cheap periods
    stub, pacer = _run([0.0004] * 3 + [0.031] + [0.0002] * 12)
    steps = [n for _, n in stub.batches]
    assert max(steps) == CATCHUP_MAX  # bounded: no 15-step burst in one go
    late = [n for n in steps if n > 1]
    # deadlines 4..18 (8..36 ms) passed during the stall: 10 steps, then the remaining 5
    assert late == [CATCHUP_MAX, 5]
    st = stub.rt_stats
    assert st["late_steps"] == sum(n - 1 for n in late) == 13
    assert st["batches"] == 2 and st["max_batch"] == CATCHUP_MAX
    assert pacer.caught_up == 13 and st["reanchors"] == 0
    # physics time = wall time again: every deadline got its step, one period each
    t_end = stub.batches[-1][0]
    assert sum(steps[:-1]) == round(t_end / DT)


def test_a_hopeless_stall_reanchors_instead_of_running_a_burst():
    stub, pacer = _run([0.0004, 0.3] + [0.0004] * 5)  # 300 ms: more than max_late periods
    assert [n for _, n in stub.batches] == [1] * 7
    assert stub.rt_stats["reanchors"] == 1 and stub.rt_stats["late_steps"] == 0


def test_series_and_setpoint_ring_keep_values_without_a_python_object_per_period():
    s = Series(16)
    for i in range(40):  # grows past its preallocation
        s.add(i * 0.5)
    np.testing.assert_array_equal(s.values(), np.arange(40) * 0.5)
    ring = SetpointRing()
    for k in range(1, RING + 10):
        ring.put(k, np.full(6, k, float))
    assert ring.get(RING + 9)[0] == RING + 9
    assert ring.get(10)[0] == 10
    assert ring.get(9) is None  # overwritten: older than the ring
    assert ring.get(RING + 10) is None  # not sent yet


class _CommandLog:
    """What TwinArm uses of the twin for its servo commands."""

    dt = DT

    def __init__(self):
        self.commands: list[tuple[np.ndarray, np.ndarray]] = []
        self.servos = {"left": SimpleNamespace(q_ref=np.zeros(6))}

    def command(self, arm, q, qd=None):
        self.commands.append((np.array(q, float), np.array(qd, float)))

    def gripper_width(self, arm):
        return 0.1


def test_a_missing_setpoint_is_extrapolated_briefly_then_held_without_feed_forward():
    from twin.server import FF_PERIODS, TwinArm

    tw = _CommandLog()
    arm = TwinArm(tw, "left")
    arm.no_setpoint()
    assert tw.commands == []  # nothing applied yet: nothing to extrapolate
    q, qd = np.full(6, 0.5), np.r_[1.0, np.zeros(5)]
    arm.servo(q, qd)
    for _ in range(FF_PERIODS + 3):
        arm.no_setpoint()
    cmds = tw.commands[1:]
    assert len(cmds) == FF_PERIODS + 1  # extrapolations, then one hold; then nothing new
    for k, (qc, qdc) in enumerate(cmds[:FF_PERIODS], start=1):
        np.testing.assert_allclose(qc, q + qd * DT * k)
        np.testing.assert_array_equal(qdc, qd)
    q_hold, qd_hold = cmds[-1]
    np.testing.assert_allclose(q_hold, q + qd * DT * FF_PERIODS)
    np.testing.assert_array_equal(qd_hold, np.zeros(6))
    arm.servo(q + 0.01, qd)  # the stream resumes: followed directly again
    assert arm.missed == 0
    arm.hold()
    n = len(tw.commands)
    arm.no_setpoint()
    assert len(tw.commands) == n  # a held arm stays where hold put it


class _StaleLink:
    """What _Stream.check reads of the link, on a fake clock: one arm whose last state
    arrived at `state_wall`; `wait_for` lets the fake receive path deliver a state
    `deliver_after` [s] into the wait (None: nothing arrives) and records the waits."""

    def __init__(self, clock: FakeClock, state_wall: float, deliver_after: float | None):
        from link import protocol as P

        self.clock, self.deliver_after = clock, deliver_after
        self.prefix, self.session_id = "bicell", 7
        state = P.State(
            t=0.0,
            q=np.zeros(6),
            qd=np.zeros(6),
            gripper_width=0.05,
            applied_seq=0,
            mode=int(P.Mode.TRACKING),
            faults=0,
            session=7,
        )
        self.arms = {"left": SimpleNamespace(alive=True, state=state, state_wall=state_wall)}
        self.waits: list[float] = []

    def wait_for(self, pred, timeout: float) -> bool:
        self.waits.append(timeout)
        if self.deliver_after is not None and self.deliver_after <= timeout:
            self.clock.advance(self.deliver_after)
            self.arms["left"].state_wall = self.clock()
        else:
            self.clock.advance(timeout)
        return bool(pred())


def _stream(link: _StaleLink, clock: FakeClock):
    from executor.run import ExecConfig, _Stream

    plan = SimpleNamespace(q_start={"left": np.zeros(6)}, duration=1.0, phases=[])
    return _Stream(plan, link, ExecConfig(), None, lockstep=False, clock=clock)


def test_after_its_own_stall_the_executor_lets_queued_states_arrive_before_judging_age():
    from executor.run import RECEIVE_GRACE_S

    c = FakeClock(100.0)
    link = _StaleLink(c, state_wall=100.0 - 0.060, deliver_after=0.0004)  # 60 ms "old"
    st = _stream(link, c)
    st.late_now = 0.058  # the stream's own wait returned 58 ms late: this process stalled
    st.check()  # no abort: the state queued behind the stall arrives 0.4 ms into the wait
    assert link.waits == [RECEIVE_GRACE_S] and st.stall_graces == 1
    assert st.ages.values() == pytest.approx([0.0])


def test_a_silent_robot_is_still_stale_after_the_grace_and_without_a_stall_at_once():
    from executor.run import RECEIVE_GRACE_S, Abort

    c = FakeClock(100.0)
    link = _StaleLink(c, state_wall=100.0 - 0.060, deliver_after=None)  # the twin froze
    st = _stream(link, c)
    st.late_now = 0.058
    with pytest.raises(Abort, match=r"state of 'left' is 65 ms old \(limit 50 ms\)"):
        st.check()
    assert link.waits == [RECEIVE_GRACE_S]  # judged 5 ms later, not more
    c2 = FakeClock(100.0)
    link2 = _StaleLink(c2, state_wall=100.0 - 0.051, deliver_after=0.0001)
    st2 = _stream(link2, c2)
    st2.late_now = 0.0001  # on time: the executor did not stall, the robot went quiet
    with pytest.raises(Abort, match=r"state of 'left' is 51 ms old"):
        st2.check()
    assert link2.waits == [] and st2.stall_graces == 0


def test_the_first_check_after_the_realtime_set_up_gives_the_receive_path_its_grace():
    from executor.run import RECEIVE_GRACE_S, Abort

    c = FakeClock(100.0)
    link = _StaleLink(c, state_wall=100.0 - 0.300, deliver_after=0.0002)
    st = _stream(link, c)
    st.late_now = 0.0  # the pacer was made after the set-up: its first wait is on time
    st.paused_s = 0.300  # but the set-up held this process (and its receive path) 300 ms
    st.check()
    assert link.waits == [RECEIVE_GRACE_S] and st.stall_graces == 1 and st.paused_s == 0.0
    link.arms["left"].state_wall = c() - 0.051  # later, on time, a quiet robot: at once
    with pytest.raises(Abort, match=r"state of 'left' is 51 ms old"):
        st.check()
    assert link.waits == [RECEIVE_GRACE_S]
    c2 = FakeClock(100.0)
    link2 = _StaleLink(c2, state_wall=100.0 - 0.300, deliver_after=None)  # frozen at start
    st2 = _stream(link2, c2)
    st2.paused_s = 0.300
    with pytest.raises(Abort, match=r"state of 'left' is 305 ms old"):
        st2.check()


def test_stolen_cpu_time_is_the_steal_column_of_proc_stat(tmp_path):
    import os

    from benchmarks.exec import stolen_s

    f = tmp_path / "stat"
    f.write_text("cpu  1430161 298979 204687 469132 1701 0 11463 9588 0 0\ncpu0 1 2 3\n")
    assert stolen_s(str(f)) == pytest.approx(9588 / os.sysconf("SC_CLK_TCK"))
    f.write_text("cpu  1 2 3\n")  # a kernel without the column
    assert stolen_s(str(f)) == 0.0
    assert stolen_s(str(tmp_path / "missing")) == 0.0


def test_the_exec_bench_counts_completions_by_the_cpu_time_stolen_during_each_run():
    import json

    from benchmarks.exec import _markdown

    doc = json.loads((Path(__file__).resolve().parents[2] / "results/exec_bench.json").read_text())
    for r in doc["rows"][3:]:
        r["per_run_missed_pct_stolen_ms_per_s"] = []
    doc["rows"][3]["per_run_missed_pct_stolen_ms_per_s"] = [
        [0.0, 1.0, 1.0], [0.5, 2.0, 1.0], [20.0, 150.0, 0.0], [10.0, 120.0, 1.0],
        [1.0, 50.0],  # a file written before completions were recorded
    ]  # fmt: skip
    md = _markdown(doc, 10.0, 20, ["cup"], True)
    assert "| 0.0-3.5 ms/s | 2 | 2/2 | 0.250 % |" in md
    assert "| >= 100.0 ms/s | 2 | 1/2 | 15.000 % |" in md
    assert "| 14.0-100.0 ms/s | 1 | – | 1.000 % |" in md
