"""One realtime set-up: the executor's stream (plans and calibration), the twin server's
realtime loop and the UR bridge's loop all run inside link.robot_side.RealtimeMode, the one
context manager that raises the priority, freezes the set-up's objects, disables the garbage
collector (where the caller collects in its idle time) and shortens the switch interval."""

import gc
import sys
import threading
from types import SimpleNamespace

import numpy as np
import pytest

from link import protocol as P
from link import robot_side
from link.robot_side import SWITCH_INTERVAL_S, RealtimeMode


@pytest.fixture
def entered(monkeypatch):
    """[(what, RealtimeMode instance)] of every enter and leave, in order."""
    log = []
    enter, leave = RealtimeMode.enter, RealtimeMode.leave

    def spy_enter(self):
        log.append(("enter", self))
        return enter(self)

    def spy_leave(self):
        log.append(("leave", self))
        leave(self)

    monkeypatch.setattr(RealtimeMode, "enter", spy_enter)
    monkeypatch.setattr(RealtimeMode, "leave", spy_leave)
    return log


def _inside(seen: list):
    """What the loop sees while it runs: (gc enabled, the switch interval)."""
    seen.append((gc.isenabled(), sys.getswitchinterval()))


def _one_mode(log) -> RealtimeMode:
    assert [w for w, _ in log] == ["enter", "leave"]
    assert log[0][1] is log[1][1] and type(log[0][1]) is robot_side.RealtimeMode
    return log[0][1]


def test_the_twin_server_the_bridge_and_the_executor_share_one_realtime_mode():
    import executor.bridges.server as bridge
    import executor.stream as stream
    import twin.server as twin

    assert twin.RealtimeMode is bridge.RealtimeMode is stream.RealtimeMode is RealtimeMode
    assert not hasattr(twin, "RtPriority")  # no second set-up inline


def test_the_twin_servers_realtime_loop_runs_inside_realtime_mode(entered):
    from twin.server import TwinServer

    gc_was, switch_was, seen = gc.isenabled(), sys.getswitchinterval(), []
    stub = SimpleNamespace(
        lockstep=False, rt_priority=False, priority_note="", _realtime_loop=lambda: _inside(seen)
    )
    TwinServer.serve(stub)
    mode = _one_mode(entered)
    assert mode.prio is None and stub.priority_note == "realtime priority: off" == mode.note
    assert seen == [(False, SWITCH_INTERVAL_S)]  # collections only in the loop's idle time
    assert (gc.isenabled(), sys.getswitchinterval()) == (gc_was, switch_was)


def test_the_bridges_loop_runs_inside_the_same_realtime_mode(entered, monkeypatch):
    import executor.bridges.server as bridge

    gc_was, switch_was, seen = gc.isenabled(), sys.getswitchinterval(), []
    monkeypatch.setattr(bridge, "_serve", lambda server, diag, stop: _inside(seen) or "clock")
    assert bridge.serve(SimpleNamespace(arm="left"), None, threading.Event()) == "clock"
    mode = _one_mode(entered)
    assert mode.prio is not None and not mode.disable_gc  # long-running: the collector stays on
    assert seen == [(gc_was, SWITCH_INTERVAL_S)]
    assert (gc.isenabled(), sys.getswitchinterval()) == (gc_was, switch_was)


def test_the_executors_realtime_stream_runs_inside_the_same_realtime_mode(entered):
    from executor.stream import ExecConfig, Stream

    state = P.State(t=0.0, q=np.zeros(6), qd=np.zeros(6), gripper_width=0.1)
    link = SimpleNamespace(arms={"left": SimpleNamespace(state=state, alive=False)})
    gc_was, switch_was, seen = gc.isenabled(), sys.getswitchinterval(), []
    with Stream(link, ExecConfig(rt_priority=False), lockstep=False) as st:
        _inside(seen)
        assert st.priority == "realtime priority: off"
    mode = _one_mode(entered)
    assert mode.prio is None and mode.disable_gc
    assert seen == [(False, SWITCH_INTERVAL_S)]
    assert (gc.isenabled(), sys.getswitchinterval()) == (gc_was, switch_was)
