"""Test helpers for the UR bridge: bridge subprocesses on the ur_rtde fake, a raw client.

Everything on loopback with fresh ports; Zenoh peer mode with scouting off (link.zenoh_cfg).
The bridge subprocesses run tests.mocks.fake_bridge, which injects the ur_rtde fake into the
bridge's command line.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from executor.procs import free_port, stop_process
from tests.executor.exec_helpers import RawClient  # (one raw client for the twin and bridges)
from tests.mocks.fake_rtde import CallLog, env_for

MOCKS = Path(__file__).resolve().parent
REPO = MOCKS.parent.parent
#: the bridge's command line with the fake injected (run with cwd=REPO)
FAKE_BRIDGE = ["-m", "tests.mocks.fake_bridge"]


def raise_priority() -> None:
    """preexec_fn: nice -10 as a robot PC would run its bridge and executor (a busy 2-core
    test box otherwise deschedules them for tens of ms); ignored without the permission."""
    try:
        os.nice(-10)
    except OSError:
        pass


class BridgeProcess:
    """The bridge on the ur_rtde fake (fake_bridge.py), or `python -m executor.bridges ur`
    itself with fake_rtde=False."""

    def __init__(self, arm: str, log_dir: Path, fake: dict | None = None, extra=(), fake_rtde=True):
        self.arm = arm
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.log_path = Path(log_dir) / f"rtde-{arm}-{time.monotonic_ns()}.jsonl"
        entry = FAKE_BRIDGE if fake_rtde else ["-m", "executor.bridges"]
        cmd = [sys.executable, *entry, "ur", "--arm", arm]
        cmd += ["--robot-ip", "127.0.0.1", "--listen", self.endpoint, "--exit-with-parent"]
        cmd += list(extra)
        env = env_for(self.log_path, **(fake or {}))
        env["PYTHONUNBUFFERED"] = "1"
        self.proc = subprocess.Popen(
            cmd,
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=raise_priority,
        )
        self.first_line = self._first_line(30.0)

    def _first_line(self, timeout: float) -> str:
        out = []
        t = threading.Thread(target=lambda: out.append(self.proc.stdout.readline()), daemon=True)
        t.start()
        t.join(timeout)
        line = out[0] if out else ""
        if "bridge ur" not in line:
            err = self.stop()
            raise RuntimeError(f"bridge {self.arm} did not start: {line!r} {err}")
        return line

    def stop(self) -> str:
        """SIGTERM, wait; returns stderr."""
        stop_process(self.proc, grace_s=15)
        self.stderr = self.proc.stderr.read() if self.proc.stderr else ""
        return self.stderr

    def call_log(self) -> CallLog:
        self.stop()
        return CallLog.load(self.log_path)


def stream(client: RawClient, arm, session, q0, t0, n, dq=None, seq0=1, period=0.002, sends=None):
    """n setpoints on a drift-free 2 ms schedule from q0 moving dq per step; returns
    (last q, last seq, monotonic time of the last send). sends: a list that gets every
    send time (to tell whether this process itself stalled)."""
    q = np.asarray(q0, float).copy()
    dq = np.zeros(6) if dq is None else np.asarray(dq, float)
    start = time.monotonic()
    t_send = start
    for i in range(n):
        seq = seq0 + i
        q = q + dq
        t_send = client.servo(arm, session, seq, t0 + seq * period, q, dq / period)
        if sends is not None:
            sends.append(t_send)
        delay = start + (i + 1) * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return q, seq0 + n - 1, t_send


def expected_commands(plan, arm: str) -> np.ndarray:
    """The distinct q the executor commands an arm, in order: the start, then every motion
    sample after each phase's first (the executor's holds repeat the last one)."""
    out = [np.asarray(plan.q_start[arm], float)]
    for ph in plan.phases:
        if ph.is_motion and arm in ph.arms:
            out.extend(np.asarray(ph.q[arm][1:], float))
    out = np.array(out)
    # a servoJ target cannot tell repeated samples apart (an arm that waits inside a motion
    # phase): keep the first of each run of equal samples
    return out[np.r_[True, np.any(np.diff(out, axis=0) != 0, axis=1)]]


def plan_indices(servo_q: np.ndarray, expected: np.ndarray, tol: float = 1e-9, window=600):
    """The servoJ targets walked through the plan samples in order, each matched within
    `window` ahead of the last match: (the plan index of each target, -1 for one that is no
    plan sample there; plan samples superseded, i.e. passed over between matches)."""
    j, skipped, idx = 0, 0, np.full(len(servo_q), -1)
    for i, q in enumerate(servo_q):
        hit = np.flatnonzero(np.max(np.abs(expected[j : j + window + 1] - q), axis=1) <= tol)
        if hit.size:
            skipped += max(0, int(hit[0]) - 1)
            j += int(hit[0])
            idx[i] = j
    return idx, skipped


def match_plan(servo_q: np.ndarray, expected: np.ndarray, tol: float = 1e-9, max_skip=60):
    """Walk servoJ targets through the expected commands in order (plan_indices). Returns
    (matched index per call, number of expected samples never sent to servoJ); raises
    AssertionError on a target that is not a plan sample within tol (in order, at most
    max_skip ahead)."""
    idx, skipped = plan_indices(servo_q, expected, tol, window=max_skip)
    off = np.flatnonzero(idx < 0)
    if off.size:
        i = int(off[0])
        j = int(idx[i - 1]) if i else 0
        d = np.max(np.abs(expected[j] - servo_q[i]))
        raise AssertionError(f"servoJ #{i}: q not a plan sample near #{j} (off {d:.3g} rad)")
    return idx, skipped


def kill_tree(procs) -> None:
    for p in procs:
        if p.proc.poll() is None:
            os.kill(p.proc.pid, signal.SIGKILL)


EXEC = [sys.executable, "-m", "executor", "run"]
#: the full-run tests tolerate a descheduled executor on a busy 2-core box; the 20 ms
#: default setpoint timeout is what test_bridge_safety.py checks
LOADED_BOX = ["--setpoint-timeout", "0.5"]


def run_executor(plan_path, bridges, tmp_path, timeout=120, stale_ms=1000):
    """stale_ms: the executor's state-age limit, raised from 50 ms for a loaded test box."""
    summ = tmp_path / f"summary-{bridges[0].arm}.json"
    cmd = EXEC + [str(plan_path), "--no-rrd", "--quiet", "--summary", str(summ)]
    # the fake's first-order response lags more when the box is busy: the full-run tests
    # check rates and setpoints, the tracking-error abort is tested against the twin
    cmd += ["--stale-ms", str(stale_ms), "--track-err", "0.3"]
    for b in bridges:
        cmd += ["--connect", b.endpoint]
    p = subprocess.run(
        cmd,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=raise_priority,
    )
    m = json.loads(summ.read_text()) if summ.exists() else {}
    return p, m
