"""A fake of ur_rtde 1.6.5's `rtde_control` / `rtde_receive` for tests (no robot, no wheel).

Module-level `RTDEControlInterface` and `RTDEReceiveInterface` with the method names of the
real wheel (docs/libraries.md section 3): `servoJ` takes its six arguments positionally only,
`initPeriod` returns a `datetime.timedelta` (pybind11's steady_clock time point) and
`waitPeriod(t)` sleeps until `t + 1/frequency`. Both interfaces of one hostname share one
simulated arm whose joints follow the servoJ target with a first-order response (`tau`).

Every call is appended to `CALL_LOG` (a `CallLog`: time.monotonic() stamp, interface,
method, arguments). Inside a bridge subprocess the fake is configured by the environment
variable `FAKE_RTDE_CONFIG` (JSON, see `FakeConfig`) and the log is written as JSON lines to
`log` when the process exits or `disconnect()` is called, so a test reads it back with
`CallLog.load(path)`. Injectable faults: a protective stop after n servoJ calls, an
unreachable host, RTDE refused, remote control off.

Test-only: injected into the bridge by the tests (`fake_bridge.py`, or `rtde=fake_rtde` in
process); the bridge has no option that loads it.
"""

from __future__ import annotations

import atexit
import datetime
import json
import math
import os
import sys
import threading
import time
from dataclasses import asdict, dataclass, field

HOME = [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]


@dataclass
class FakeConfig:
    """What the fake robot does (env FAKE_RTDE_CONFIG as JSON, every field optional)."""

    q0: list = field(default_factory=lambda: list(HOME))  #: (6,) [rad] initial joints
    tau: float = 0.01  #: [s] first-order joint response time constant
    log: str | None = None  #: JSON-lines call log written at exit / disconnect
    protective_stop_after: int | None = None  #: protective stop after this many servoJ calls
    fail: str | None = None  #: constructor fault: "unreachable", "refused" or "remote_off"
    log_reads: bool = False  #: also log getActualQ & co (500 Hz: large logs)


@dataclass(frozen=True)
class Call:
    t: float  #: [s] time.monotonic() when the call started
    iface: str  #: "control" or "receive"
    name: str  #: method name
    args: tuple


class CallLog:
    """Every call the fake received, in order (thread-safe append)."""

    def __init__(self, calls=None):
        self._lock = threading.Lock()
        self.calls: list[Call] = list(calls or [])

    def add(self, iface: str, name: str, args=()) -> None:
        with self._lock:
            self.calls.append(Call(time.monotonic(), iface, name, tuple(args)))

    def of(self, name: str) -> list[Call]:
        return [c for c in self.calls if c.name == name]

    def times(self, name: str) -> list[float]:
        return [c.t for c in self.calls if c.name == name]

    def names(self) -> list[str]:
        return [c.name for c in self.calls]

    def first(self, name: str) -> Call | None:
        return next((c for c in self.calls if c.name == name), None)

    def after(self, t: float, name: str) -> list[Call]:
        return [c for c in self.calls if c.name == name and c.t > t]

    def clear(self) -> None:
        with self._lock:
            self.calls.clear()

    def save(self, path) -> None:
        with self._lock, open(path, "w") as f:
            for c in self.calls:
                f.write(json.dumps([c.t, c.iface, c.name, _plain(c.args)]) + "\n")

    @staticmethod
    def load(path) -> CallLog:
        calls = []
        with open(path) as f:
            for line in f:
                t, iface, name, args = json.loads(line)
                calls.append(Call(t, iface, name, tuple(args)))
        return CallLog(calls)


def _plain(x):
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, datetime.timedelta):
        return x.total_seconds()
    return x


CALL_LOG = CallLog()
CONFIG = FakeConfig(**json.loads(os.environ.get("FAKE_RTDE_CONFIG", "{}")))


class _Arm:
    """The simulated arm: joints follow the servo target with a first-order lag."""

    def __init__(self, cfg: FakeConfig):
        self.cfg = cfg
        self.t_boot = time.monotonic() - 1000.0  # the controller has been up a while
        self.q = [float(x) for x in cfg.q0]
        self.qd = [0.0] * 6
        self.target: list | None = None
        self.t_last = time.monotonic()
        self.servoj_calls = 0
        self.protective_stop = False
        self.lock = threading.Lock()

    def advance(self) -> None:
        with self.lock:
            now = time.monotonic()
            dt, self.t_last = now - self.t_last, now
            if self.target is None or self.protective_stop or dt <= 0:
                self.qd = [0.0] * 6
                return
            a = 1.0 - math.exp(-dt / self.cfg.tau)
            new = [q + a * (g - q) for q, g in zip(self.q, self.target)]
            self.qd = [(n - q) / dt for n, q in zip(new, self.q)]
            self.q = new


_ARMS: dict[str, _Arm] = {}


def arm(hostname: str) -> _Arm:
    if hostname not in _ARMS:
        _ARMS[hostname] = _Arm(CONFIG)
    return _ARMS[hostname]


def _constructor_faults(hostname: str) -> None:
    if CONFIG.fail == "unreachable":
        raise RuntimeError(f"Timeout connecting to {hostname} at 30004")
    if CONFIG.fail == "refused":
        raise RuntimeError(f"Could not connect to: {hostname} at 30004, verify the IP")
    if CONFIG.fail == "remote_off":
        raise RuntimeError("ur_rtde: Please enable remote control on the robot!")


class RTDEReceiveInterface:
    def __init__(self, hostname, frequency=-1.0, variables=(), verbose=False, *_):
        CALL_LOG.add("receive", "RTDEReceiveInterface", (hostname, frequency))
        _constructor_faults(hostname)
        self._arm = arm(hostname)
        self._connected = True

    def _log(self, name):
        if CONFIG.log_reads:
            CALL_LOG.add("receive", name)

    def getActualQ(self):
        self._log("getActualQ")
        self._arm.advance()
        return list(self._arm.q)

    def getActualQd(self):
        self._log("getActualQd")
        return list(self._arm.qd)

    def getActualTCPPose(self):
        self._log("getActualTCPPose")
        return [0.0, -0.5, 0.5, 0.0, 3.1416, 0.0]

    def getTimestamp(self):
        self._log("getTimestamp")
        return time.monotonic() - self._arm.t_boot

    def getSafetyMode(self):
        self._log("getSafetyMode")
        return 3 if self._arm.protective_stop else 1  # PROTECTIVE_STOP, NORMAL

    def getRobotMode(self):
        self._log("getRobotMode")
        return 7  # RUNNING

    def isProtectiveStopped(self):
        self._log("isProtectiveStopped")
        return self._arm.protective_stop

    def isEmergencyStopped(self):
        self._log("isEmergencyStopped")
        return False

    def isConnected(self):
        return self._connected

    def disconnect(self):
        CALL_LOG.add("receive", "disconnect")
        self._connected = False
        _write_log()


class RTDEControlInterface:
    FLAG_UPLOAD_SCRIPT = 1

    def __init__(self, hostname, frequency=-1.0, flags=1, ur_cap_port=50002, rt_priority=0):
        CALL_LOG.add("control", "RTDEControlInterface", (hostname, frequency))
        _constructor_faults(hostname)
        self._arm = arm(hostname)
        self._dt = 0.002 if frequency <= 0 else 1.0 / frequency
        self._connected = True
        self._running = True

    def initPeriod(self):
        return datetime.timedelta(seconds=time.monotonic())

    def waitPeriod(self, t_cycle_start):
        left = t_cycle_start.total_seconds() + self._dt - time.monotonic()
        if left > 0:
            time.sleep(left)

    def servoJ(self, q, speed, acceleration, time_, lookahead_time, gain, /):
        CALL_LOG.add(
            "control", "servoJ", (list(q), speed, acceleration, time_, lookahead_time, gain)
        )
        a = self._arm
        if not self._running or a.protective_stop:
            return False
        if not 0.03 <= lookahead_time <= 0.2 or not 100 <= gain <= 2000:
            raise RuntimeError("servoJ: lookahead_time or gain out of range")
        a.advance()
        with a.lock:
            a.target = [float(x) for x in q]
            a.servoj_calls += 1
            n = CONFIG.protective_stop_after
            if n is not None and a.servoj_calls >= n:
                a.protective_stop = True
        return True

    def servoStop(self, a=10.0, /):
        CALL_LOG.add("control", "servoStop", (a,))
        self._arm.advance()
        with self._arm.lock:
            self._arm.target = None
        return True

    def stopJ(self, a=2.0, asynchronous=False, /):
        CALL_LOG.add("control", "stopJ", (a,))
        return True

    def stopScript(self):
        CALL_LOG.add("control", "stopScript")
        self._running = False

    def reuploadScript(self):
        CALL_LOG.add("control", "reuploadScript")
        self._running = True
        return True

    def isProgramRunning(self):
        return self._running and not self._arm.protective_stop

    def isConnected(self):
        return self._connected

    def getRobotStatus(self):
        return 3 if self._running else 1  # bit 0 power on, bit 1 program running

    def disconnect(self):
        CALL_LOG.add("control", "disconnect")
        self._connected = False
        _write_log()


def _write_log() -> None:
    if CONFIG.log:
        CALL_LOG.save(CONFIG.log)


atexit.register(_write_log)


def env_for(log_path, **config) -> dict:
    """Environment for a bridge subprocess running on this fake."""
    cfg = FakeConfig(log=str(log_path), **config)
    return dict(os.environ, FAKE_RTDE_CONFIG=json.dumps(asdict(cfg)))


if "pytest" in sys.modules:  # not inside a bridge subprocess
    import pytest

    @pytest.fixture
    def rtde_call_log():
        """The in-process call log, emptied before and after the test (import this fixture;
        a bridge subprocess's log: `CallLog.load(path)`)."""
        CALL_LOG.clear()
        _ARMS.clear()
        yield CALL_LOG
        CALL_LOG.clear()
        _ARMS.clear()
