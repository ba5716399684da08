"""The robot side of the protocol on Zenoh, shared by the MuJoCo twin and the UR12e bridges.

One `ArmServer` per arm: the rules of `link.arm_core.ArmCore` (validation, sessions and
ownership, hold) on a Zenoh session. It subscribes to `<prefix>/<arm>/servo`, `.../gripper`
and `.../hold`, watches the executor's token `<prefix>/executor/alive`, declares
`<prefix>/<arm>/alive`, answers `<prefix>/<arm>/info` and publishes `<prefix>/<arm>/state`.

What moves the arm is an `ArmBackend` (the twin's physics, or ur_rtde on a real arm). The
owner runs the loop: `run_realtime` below for one or more arms paced at 500 Hz, or its own
(the twin's lockstep) using `next_setpoint`, `apply`, `check_timeout`, `service_gripper`
and `publish`. Time comes from the injected `clock` (default `time.monotonic`).
"""

from __future__ import annotations

import gc
import os
import sys
import threading
import time

import zenoh

from link import protocol as P
from link.arm_core import (  # noqa: F401 (re-exported: the robot side's public names)
    Applied,
    ArmBackend,
    ArmCore,
    Clock,
    Counters,
    Reading,
)


class ArmServer(ArmCore):
    """The protocol endpoint of one arm on a shared Zenoh session."""

    def __init__(
        self,
        session: zenoh.Session,
        arm: str,
        backend: ArmBackend,
        limits: P.Limits,
        info: P.Info,
        prefix: str = P.DEFAULT_PREFIX,
        **core,
    ):
        """core: ArmCore's keyword arguments (setpoint_timeout, clock, ...)."""
        super().__init__(arm, backend, limits, **core)
        self.prefix = prefix
        k = lambda what: P.key(prefix, arm, what)  # noqa: E731
        self._pub = session.declare_publisher(
            k("state"), express=True, congestion_control=zenoh.CongestionControl.DROP
        )
        self._subs = [
            session.declare_subscriber(k("servo"), self._on_servo),
            session.declare_subscriber(k("gripper"), self._on_gripper),
            session.declare_subscriber(k("hold"), self._on_hold),
            session.liveliness().declare_subscriber(
                P.executor_alive_key(prefix), self._on_executor, history=True
            ),
        ]
        self._info_bytes = info.encode()
        self._queryable = session.declare_queryable(k("info"), self._on_info)
        self._token = session.liveliness().declare_token(k("alive"))

    # --- Zenoh callbacks (Zenoh threads) ----------------------------------------------------
    def _on_servo(self, sample) -> None:
        self.handle_servo(sample.payload.to_bytes())

    def _on_gripper(self, sample) -> None:
        self.handle_gripper(sample.payload.to_bytes())

    def _on_hold(self, sample) -> None:
        self.handle_hold(sample.payload.to_bytes())

    def _on_executor(self, sample) -> None:
        self.handle_executor(sample.kind == zenoh.SampleKind.PUT)

    def _on_info(self, query) -> None:
        query.reply(query.key_expr, self._info_bytes)

    def emit(self, buf: bytes) -> None:
        self._pub.put(buf)

    def close(self) -> None:
        for h in (self._token, self._queryable, self._pub, *self._subs):
            try:
                h.undeclare()
            except Exception:  # noqa: BLE001 (best effort on shutdown)
                pass


SPIN_MAX_S = 0.00025  #: [s] at most this much of a period is spun instead of slept


class Pacer:
    """Drift-free periodic schedule: deadline k = t0 + k * period (injected clock, sleep).

    A hybrid wait that does not oversleep: it sleeps until `margin` before the deadline,
    then spins (calling `spin`, by default os.sched_yield, which lets other threads run)
    until the deadline. `margin` is learned from how much `sleep` overslept: the largest
    recent oversleep, decaying by `margin_decay` per period, capped at `spin_max`. A sleep
    that never oversleeps (a fake clock's) therefore never spins.
    """

    def __init__(
        self,
        period: float,
        max_late: int = 50,
        clock: Clock = time.monotonic,
        sleep=None,
        spin=None,
        spin_max: float = SPIN_MAX_S,
        margin_decay: float = 0.99,
    ):
        self.period, self.max_late = period, max_late
        self.clock = clock
        self.sleep = time.sleep if sleep is None else sleep
        self.spin = os.sched_yield if spin is None else spin
        self.spin_max, self.margin_decay = spin_max, margin_decay
        self.margin = 0.0  #: [s] sleep ends this long before the deadline
        self.t0 = clock()
        self.k = 0
        self.overruns = 0  #: times the schedule was re-anchored after falling behind
        self.spins = 0  #: spin calls (busy-wait iterations) so far
        self.caught_up = 0  #: deadlines consumed by catch_up (steps run late, in batches)

    def wait(self) -> float:
        """Wait for the next deadline; returns how late [s] it was reached."""
        self.k += 1
        deadline = self.t0 + self.k * self.period
        now = self.clock()
        left = deadline - now
        decayed = self.margin * self.margin_decay
        if left > self.margin:
            want = left - self.margin
            self.sleep(want)
            t = self.clock()
            over = (t - now) - want  # how much the sleep overslept
            self.margin = min(self.spin_max, max(decayed, over))
            now = t
        else:
            self.margin = decayed
        while now < deadline:
            self.spin()
            self.spins += 1
            now = self.clock()
        late = now - deadline
        if late > self.max_late * self.period:  # hopelessly behind: re-anchor, don't burst
            self.overruns += 1
            self.t0, self.k = now, 0
        return late

    def due(self, now: float | None = None) -> int:
        """Deadlines after the current one that have already passed (0 when on time)."""
        now = self.clock() if now is None else now
        return max(0, int((now - self.t0) / self.period) - self.k)

    def catch_up(self, limit: int, now: float | None = None) -> int:
        """Consume up to `limit` deadlines that already passed (the caller runs one period
        of work for each, back to back); returns how many it consumed."""
        n = min(self.due(now), max(limit, 0))
        self.k += n
        self.caught_up += n
        return n


RT_FIFO_PRIORITY = 20  #: SCHED_FIFO priority of the realtime loops (1..99; IRQ threads are 50)
RT_NICE = -10  #: the fallback when SCHED_FIFO is refused but a lower nice value is not
#: threads raised besides the calling one: Zenoh's runtime and every thread that runs Python
#: (named "python": zenoh-python's callback threads among them). A thread that takes the GIL
#: at normal priority can be preempted while holding it and stall the realtime loop waiting
#: for it (priority inversion). Not Rerun's or the allocator's threads.
RT_THREAD_PREFIXES = ("app-", "net-", "acc-", "rx-", "tx-", "python")


class RtPriority:
    """The realtime priority of this process's threads, and how to give it back.

    `raise_()` tries SCHED_FIFO (priority RT_FIFO_PRIORITY) for the calling thread and the
    threads whose name starts with one of `prefixes` (threads started later inherit their
    creator's), else nice RT_NICE, else nothing; `note` is one line saying what it got
    (docs/realtime.md). `restore()` puts every changed thread back. Linux only; elsewhere a
    no-op with a note.
    """

    def __init__(
        self,
        fifo_priority: int = RT_FIFO_PRIORITY,
        nice: int = RT_NICE,
        prefixes: tuple[str, ...] = RT_THREAD_PREFIXES,
    ):
        self.fifo_priority, self.nice, self.prefixes = fifo_priority, nice, prefixes
        self.kind = "normal"  #: "fifo", "nice" or "normal"
        self.note = ""
        self._changed: list[tuple[int, int, int, int]] = []  # tid, policy, prio, nice

    def threads(self) -> list[int]:
        """The calling thread's id and those of the named threads."""
        me = threading.get_native_id()
        out = [me]
        try:
            tids = sorted(int(t) for t in os.listdir("/proc/self/task"))
        except OSError:
            return out
        for tid in tids:
            try:
                with open(f"/proc/self/task/{tid}/comm") as f:
                    name = f.read().strip()
            except OSError:
                continue
            if tid != me and name.startswith(self.prefixes):
                out.append(tid)
        return out

    def raise_(self) -> RtPriority:
        if not hasattr(os, "sched_setscheduler"):
            self.note = "realtime priority: not available on this system (normal priority)"
            return self
        fifo_err = nice_err = None
        for tid in self.threads():
            try:
                old = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
                old_nice = os.getpriority(os.PRIO_PROCESS, tid)
            except OSError:
                continue  # the thread ended meanwhile
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(self.fifo_priority))
                self._changed.append((tid, *old, old_nice))
                self.kind = "fifo"
                continue
            except OSError as e:
                fifo_err = e
            try:
                os.setpriority(os.PRIO_PROCESS, tid, min(self.nice, old_nice))
                self._changed.append((tid, *old, old_nice))
                if self.kind == "normal":
                    self.kind = "nice"
            except OSError as e:
                nice_err = e
        if self.kind == "fifo":
            self.note = f"realtime priority: SCHED_FIFO {self.fifo_priority}"
        elif self.kind == "nice":
            self.note = (
                f"realtime priority: SCHED_FIFO not permitted ({_why(fifo_err)}), "
                f"nice {self.nice} instead (docs/realtime.md)"
            )
        else:
            self.note = (
                f"realtime priority: not permitted ({_why(fifo_err or nice_err)}), normal "
                "priority; a busy machine will delay the 500 Hz loop (docs/realtime.md)"
            )
        return self

    def restore(self) -> None:
        for tid, policy, prio, nice in self._changed:
            try:
                os.sched_setscheduler(tid, policy, os.sched_param(prio))
                os.setpriority(os.PRIO_PROCESS, tid, nice)
            except OSError:
                pass  # the thread ended, or lowering back was refused: nothing to undo
        self._changed.clear()
        self.kind = "normal"


def _why(e: OSError | None) -> str:
    return e.strerror if e is not None and e.strerror else "refused"


def run_realtime(servers: list[ArmServer], step, stop: threading.Event, period=P.PERIOD_S):
    """The 500 Hz robot loop: apply setpoints, `step()` the backend(s), publish states.

    step: advances the shared physics by one period (the twin) or waits for the robot's
    period (a bridge whose backend paces itself: pass a no-op and a Pacer is still used).
    """
    clock = servers[0].clock if servers else time.monotonic
    pacer = Pacer(period, clock=clock)
    while not stop.is_set():
        for s in servers:
            s.tick_realtime()
        step()
        for s in servers:
            s.publish()
        pacer.wait()
    return pacer


SWITCH_INTERVAL_S = 0.0005  #: [s] realtime: the GIL is handed over at least this often


class RealtimeMode:
    """What a process looks like while its 500 Hz loop runs: the one realtime set-up of the
    project, used by the executor's stream (executor.stream.Stream, for plans and for
    calibration), the twin server's realtime loop and the UR bridge's loop. Priority raised
    where permitted (`RtPriority`, if `priority`), the set-up's objects frozen out of the
    garbage collector, the collector disabled (if `disable_gc`: the caller collects young
    objects where it has time), a short GIL switch interval.

    A context manager (`with RealtimeMode() as rt:`; `rt.note` is RtPriority's one line),
    or `enter()` (returns the note) and `leave()`, which undoes it all."""

    def __init__(self, priority: bool = True, disable_gc: bool = True):
        self.prio = RtPriority() if priority else None
        self.disable_gc = disable_gc
        self.switch = sys.getswitchinterval()
        self.note = ""  #: what priority it got (one line), once entered

    def enter(self) -> str:
        note = "realtime priority: off"
        if self.prio is not None:
            note = self.prio.raise_().note
        self.switch = sys.getswitchinterval()
        gc.collect()
        gc.freeze()  # the set-up's objects are never scanned again
        if self.disable_gc:
            gc.disable()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self.note = note
        return note

    def leave(self) -> None:
        sys.setswitchinterval(self.switch)
        gc.enable()
        gc.unfreeze()
        if self.prio is not None:
            self.prio.restore()

    def __enter__(self) -> RealtimeMode:
        self.enter()
        return self

    def __exit__(self, *exc) -> None:
        self.leave()
