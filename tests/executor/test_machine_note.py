"""A realtime abort the machine may have caused says so in its one line: how late the
stream woke, how much CPU the hypervisor took (/proc/stat's steal), and that lockstep
(FAST=1) cannot be broken by load. Exact, on an injected clock and steal counter."""

from types import SimpleNamespace

import numpy as np

from executor.stream import STALL_S, ExecConfig, Stream, read_steal_s


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _stream(lockstep=False, steal=lambda: 0.0):
    arms = {a: SimpleNamespace(state=SimpleNamespace(t=0.0, q=np.zeros(6))) for a in ("left",)}
    c = Clock()
    st = Stream(SimpleNamespace(arms=arms), ExecConfig(), lockstep, clock=c, sleep=lambda s: None,
                steal=steal)  # fmt: skip
    return st, c


def test_an_idle_machine_adds_nothing():
    st, c = _stream()
    st.lateness.add(0.0005)
    c.t += 10.0
    assert st.machine_note() == ""


def test_a_late_wake_or_stolen_cpu_is_named_with_its_figures():
    st, c = _stream()
    st.lateness.add(2 * STALL_S + 0.008)  # 16 ms late once
    c.t += 10.0
    note = st.machine_note()
    assert note.startswith(" (this machine was busy: the stream woke up to 16 ms late")
    assert "hypervisor took 0 ms/s" in note and "FAST=1" in note
    stolen = iter([0.0, 3.0])  # 3 s of CPU taken over 10 s: 300 ms/s
    st, c = _stream(steal=lambda: next(stolen))
    c.t += 10.0
    assert "the stream woke up to 0 ms late, the hypervisor took 300 ms/s" in st.machine_note()


def test_no_steal_counter_and_lockstep():
    st, c = _stream(steal=lambda: None)
    st.lateness.add(0.02)
    c.t += 1.0
    assert "hypervisor" not in st.machine_note() and "20 ms late" in st.machine_note()
    st, c = _stream(lockstep=True)
    st.lateness.add(0.02)
    assert st.machine_note() == ""
    steal = read_steal_s()  # this machine's own counter: a number of seconds, or none
    assert steal is None or steal >= 0.0
