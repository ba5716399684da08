"""The Pacer's sleep-then-spin wait and its catch-up, exactly, on a fake clock; the realtime
priority's one-line note when the system refuses it."""

import os

import pytest

from link import robot_side
from link.robot_side import Pacer, RtPriority
from tests.mocks.fake_arm import FakeClock

PERIOD = 0.002


class OversleepingClock(FakeClock):
    """sleep(dt) takes dt plus the next of `extra` (a real sleep's wake-up delay); each
    spin() call takes `spin_cost`."""

    def __init__(self, extra, spin_cost=1e-5, t=50.0):
        super().__init__(t)
        self.extra = list(extra)
        self.spin_cost = spin_cost
        self.slept: list[float] = []

    def sleep(self, dt: float) -> None:
        self.slept.append(dt)
        self.t += max(dt, 0.0) + (self.extra.pop(0) if self.extra else 0.0)

    def spin(self) -> None:
        self.t += self.spin_cost


def _pacer(c: OversleepingClock, **kw) -> Pacer:
    return Pacer(PERIOD, clock=c, sleep=c.sleep, spin=c.spin, **kw)


def test_it_learns_the_oversleep_and_then_reaches_the_deadline_without_spinning():
    c = OversleepingClock([3e-4] * 10)
    p = _pacer(c, spin_max=1e-3)
    assert p.wait() == pytest.approx(3e-4)  # the first sleep overslept: late by that much
    assert p.margin == pytest.approx(3e-4)
    for k in range(2, 6):
        late = p.wait()
        # sleeps until margin before the deadline; the oversleep lands it on the deadline
        assert late == pytest.approx(0.0, abs=1e-12)
        assert c.t == pytest.approx(50.0 + k * PERIOD)
    assert p.spins == 0
    assert c.slept[-1] == pytest.approx(PERIOD - 3e-4, rel=1e-9)


def test_a_shorter_oversleep_is_made_up_by_spinning_to_the_deadline():
    c = OversleepingClock([4e-4, 1e-4], spin_cost=1e-5)
    p = _pacer(c, margin_decay=1.0, spin_max=1e-3)
    p.wait()  # learns 0.4 ms
    spins0 = p.spins
    late = p.wait()  # sleeps to 0.4 ms before, wakes 0.3 ms early: spins the rest
    assert 0.0 <= late < 1e-5
    assert p.spins - spins0 == 30  # 0.3 ms in 10 us spins
    assert c.t == pytest.approx(50.0 + 2 * PERIOD, abs=1e-5)


def test_the_margin_is_capped_and_decays():
    c = OversleepingClock([5e-3])  # one 5 ms scheduling delay: spinning would not help
    p = _pacer(c, spin_max=5e-4, margin_decay=0.5)
    assert p.wait() == pytest.approx(5e-3)
    assert p.margin == pytest.approx(5e-4)  # capped
    p.wait()  # still behind: no sleep, the margin decays
    assert p.margin == pytest.approx(2.5e-4)
    p.wait()
    assert p.margin == pytest.approx(1.25e-4)
    assert c.t == pytest.approx(50.007)  # deadline 4 (50.008) is 1 ms ahead
    p.wait()  # sleeps to the margin before it (no oversleep any more), spins the rest
    assert p.margin == pytest.approx(6.25e-5)
    assert 0.0 <= c.t - (50.0 + 4 * PERIOD) < c.spin_cost


def test_an_exact_sleep_never_spins():
    c = FakeClock(10.0)
    p = Pacer(PERIOD, clock=c, sleep=c.sleep, spin=lambda: pytest.fail("spun"))
    for k in range(1, 50):
        c.advance(0.0007)
        assert p.wait() == 0.0 and c.t == pytest.approx(10.0 + k * PERIOD)
    assert p.spins == 0 and p.margin == 0.0


def test_catch_up_consumes_the_deadlines_that_passed_in_bounded_batches():
    c = FakeClock(0.0)
    p = Pacer(PERIOD, clock=c, sleep=c.sleep, spin=lambda: None)
    p.wait()
    c.advance(7.5 * PERIOD)  # the loop was descheduled for 15 ms
    late = p.wait()  # deadline 2 passed long ago: no sleep
    assert late == pytest.approx(6.5 * PERIOD)
    assert p.due() == 6  # deadlines 3..8 passed too
    assert p.catch_up(4) == 4 and p.k == 6
    assert p.wait() == pytest.approx(1.5 * PERIOD)  # deadline 7: still behind
    assert p.catch_up(4) == 1 and p.k == 8  # deadline 8; 9 is ahead
    assert p.caught_up == 5 and p.overruns == 0
    assert p.wait() == 0.0 and c.t == pytest.approx(9 * PERIOD)  # on schedule again
    assert p.due() == 0 and p.catch_up(4) == 0


def test_hopelessly_late_reanchors_instead_of_catching_up():
    c = FakeClock(0.0)
    p = Pacer(PERIOD, max_late=50, clock=c, sleep=c.sleep, spin=lambda: None)
    c.advance(0.2)  # 100 periods
    assert p.wait() > 50 * PERIOD and p.overruns == 1
    assert p.due() == 0 and p.catch_up(10) == 0


def _refuse(*_a, **_k):
    raise PermissionError(1, "Operation not permitted")


def test_refused_priority_says_so_in_one_line(monkeypatch):
    monkeypatch.setattr(robot_side.os, "sched_setscheduler", _refuse)
    monkeypatch.setattr(robot_side.os, "setpriority", _refuse)
    pr = RtPriority().raise_()
    assert pr.kind == "normal"
    assert "not permitted (Operation not permitted)" in pr.note and "\n" not in pr.note
    assert "docs/realtime.md" in pr.note


def test_nice_is_the_fallback_when_fifo_is_refused(monkeypatch):
    calls = []
    monkeypatch.setattr(robot_side.os, "sched_setscheduler", _refuse)
    monkeypatch.setattr(robot_side.os, "setpriority", lambda *a: calls.append(a))
    pr = RtPriority(nice=-7).raise_()
    assert pr.kind == "nice" and "nice -7" in pr.note and "SCHED_FIFO not permitted" in pr.note
    me = [c for c in calls if c[1] == __import__("threading").get_native_id()]
    assert me and me[0][2] <= -7 and me[0][0] == os.PRIO_PROCESS
    pr.restore()
    assert pr.kind == "normal"
