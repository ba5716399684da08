"""Fault injection on a secure cell (issue 17): the twin server behind user/password
authentication and the cell's ACL, on loopback (peer mode, scouting off), with the real
executor (`python -m executor run --secure`) and bare authenticated clients.

Each fault states its hold time and is checked against the twin's applied-setpoint log
(`--applied-log`): nothing invalid or foreign is ever applied, dropped counts are exact.
The rules themselves are tested exactly on a fake clock in tests/link/test_arm_core.py.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from executor.procs import free_port, stop_process
from link import protocol as P
from link.zenoh_cfg import open_session
from tests.mocks.secure_cell import SecureClient, hostile_messages, write_cell_configs

HERE = Path(__file__).resolve().parent

REPO = HERE.parent.parent
RERUN = Path(sys.executable).parent / "rerun"
KILL_HOLD_S = 0.5  #: stated: a killed executor's token goes within ms (+4 ms grace); slack
FREEZE_HOLD_S = 1.0  #: stated: a frozen executor is noticed within the lease (1 s); here
#: the setpoint timeout (0.5 s here, for a loaded test box) holds first
N_HOSTILE = 10_000


class SecureTwin:
    """`python -m twin serve cup --secure robot.yaml --applied-log ...` on a fresh port."""

    def __init__(self, cfg, tmp: Path, lockstep: bool):
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.applied_path = tmp / f"applied-{time.monotonic_ns()}.jsonl"
        cmd = [sys.executable, "-m", "twin", "serve", "cup", "--listen", self.endpoint]
        cmd += ["--lockstep"] if lockstep else ["--realtime", "--setpoint-timeout", "0.5"]
        cmd += ["--secure", str(cfg.robot), "--applied-log", str(self.applied_path)]
        env = dict(os.environ, MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        self.first_line = self.proc.stdout.readline()
        if "authenticated" not in self.first_line:
            self.stop()
            raise RuntimeError(f"secure twin did not start: {self.first_line!r}")

    def stop(self) -> str:
        stop_process(self.proc)
        return self.proc.stdout.read() if self.proc.stdout else ""

    def applied(self) -> list[dict]:
        return [json.loads(x) for x in self.applied_path.read_text().splitlines()]


def executor_cmd(plan, cfg, twin, extra=()):
    cmd = [sys.executable, "-m", "executor", "run", str(plan), "--connect", twin.endpoint]
    return cmd + ["--secure", str(cfg.executor), "--quiet", *extra]


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    return write_cell_configs(tmp_path_factory.mktemp("cell"))


def _rrd_ok(path: Path) -> bool:
    p = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True)
    return p.returncode == 0 and path.stat().st_size > 0


def test_credentials_and_acl_refuse_strangers_and_viewers(cell, tmp_path):
    """No credentials: no session, fast (a wrong password: tests/link/test_secure.py). A
    viewer: watches, queries, but its commands and executor token never reach the arm."""
    twin = SecureTwin(cell, tmp_path, lockstep=False)
    try:
        t = time.monotonic()
        with pytest.raises(zenoh.ZError):
            open_session(connect=[twin.endpoint], connect_timeout_ms=1500)
        assert time.monotonic() - t < 5.0
        v = SecureClient(cell.viewer, twin.endpoint)
        try:
            s0 = v.state("left")
            replies = list(v.session.get("bicell/left/info", timeout=5.0))
            assert replies and replies[0].ok is not None  # a viewer may query
            v.declare_executor()
            for k in range(1, 200):
                v.servo("left", 4242, k, s0.t + 0.002 * k, s0.q + np.r_[0.002 * k, 0, 0, 0, 0, 0])
                time.sleep(0.001)
            v.put("left", "hold", P.encode_hold(0, "viewer"))
            time.sleep(0.3)
            s = v.state("left")
            assert s.received == 0 and s.mode == P.Mode.IDLE and s.session == 0, s
            assert np.max(np.abs(s.q - s0.q)) < 1e-3
        finally:
            v.close()
    finally:
        out = twin.stop()
    assert twin.applied() == [], out


def test_hostile_traffic_and_a_takeover_never_touch_the_owners_session(cell, tmp_path):
    """An executor streams (holding its start q) while 10,000 hostile messages and a second
    executor's setpoints arrive: the owner completes with no fault, every one of them is
    dropped and counted, none is applied; then one invalid setpoint of the owner holds."""
    rng = np.random.default_rng(17)
    twin = SecureTwin(cell, tmp_path, lockstep=False)
    owner = other = None
    try:
        owner = SecureClient(cell.executor, twin.endpoint)
        other = SecureClient(cell.executor, twin.endpoint)  # a second executor
        owner.declare_executor()
        s0 = owner.state("left")
        q0 = s0.q.copy()
        # an earlier session that ended (END): its id must never come back
        s_old, s_own, s_take = 101, 202, 303
        owner.servo("left", s_old, 1, s0.t + 0.002, q0, P.SERVO_END)
        assert owner.wait(lambda: owner.states["left"].session == s_old, 5.0)
        assert owner.wait(lambda: owner.states["left"].mode == P.Mode.IDLE, 5.0)
        d0 = owner.state("left").dropped
        hostile = hostile_messages(rng, N_HOSTILE, q0, s_own, [s_old])
        n_own, n_take, seq_take = 1500, 0, 0
        t0 = owner.state("left").t
        owner.servo("left", s_own, 1, t0 + 0.002, q0)  # the owner's session starts first
        assert owner.wait(lambda: owner.states["left"].session == s_own, 5.0)
        start = time.monotonic()
        h = 0
        for seq in range(2, n_own + 1):
            owner.servo("left", s_own, seq, t0 + 0.002 * seq, q0)
            for _ in range(N_HOSTILE // n_own + 1):
                if h < len(hostile):
                    _, key, buf = hostile[h]
                    other.put("left", key, buf)
                    h += 1
            if seq % 3 == 0:  # the second executor tries to take the arm over
                seq_take += 1
                other.servo("left", s_take, seq_take, t0 + 0.002 * seq, q0 + 0.005)
                n_take += 1
            delay = start + 0.002 * seq - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        owner.servo("left", s_own, n_own + 1, t0 + 0.002 * (n_own + 1), q0, P.SERVO_END)
        assert h == N_HOSTILE
        assert owner.wait(lambda: owner.states["left"].applied_seq == n_own + 1, 10.0)
        n_bad = N_HOSTILE + n_take
        assert owner.wait(lambda: owner.states["left"].dropped - d0 == n_bad, 10.0), (
            owner.states["left"].dropped - d0,
            n_bad,
        )
        s = owner.state("left")
        assert s.session == s_own and s.mode == P.Mode.IDLE and s.faults == 0, s
        assert s.foreign_faults & P.Fault.FOREIGN and s.foreign_faults & P.Fault.NOT_FINITE
        # the owner's own invalid setpoint holds its next session at once
        s_bad = 404
        t1 = s.t
        for seq in range(1, 20):
            owner.servo("left", s_bad, seq, t1 + 0.002 * seq, q0)
            time.sleep(0.002)
        t_bad = time.monotonic()
        owner.servo("left", s_bad, 20, t1 + 0.04, q0 + np.r_[0, 0, 0.3, 0, 0, 0])  # huge step
        assert owner.wait(lambda: owner.states["left"].mode == P.Mode.HOLD, 5.0)
        held = next(t for t, a, x in owner.history if a == "left" and x.mode == P.Mode.HOLD)
        assert held - t_bad < KILL_HOLD_S
        assert owner.state("left").faults == P.Fault.STEP_TOO_BIG
    finally:
        for c in (owner, other):
            if c is not None:
                c.close()
        out = twin.stop()
    log = [x for x in twin.applied() if x["arm"] == "left"]
    sessions = {x["session"] for x in log}
    assert sessions == {s_old, s_own, s_bad}, (sessions, out)
    q = np.array([x["q"] for x in log])
    assert np.all(q == q0), "a setpoint other than the owner's was applied"
    assert sum(x["session"] == s_own for x in log) <= n_own + 1
    assert max(x["seq"] for x in log if x["session"] == s_bad) < 20  # the bad one: never
    assert f"foreign {{'left': {N_HOSTILE + n_take}," in out, out


def _hold_after(viewer, t_event: float, session: int) -> tuple[float, P.State]:
    assert viewer.wait(
        lambda: (
            viewer.states["left"].session == session and viewer.states["left"].mode == P.Mode.HOLD
        ),
        10.0,
    ), viewer.states["left"]
    for t, a, s in viewer.history:
        if a == "left" and s.session == session and s.mode == P.Mode.HOLD:
            return t - t_event, s
    raise AssertionError("no HOLD in the history")


@pytest.mark.parametrize("sig", ["SIGKILL", "SIGSTOP"])
def test_executor_killed_or_frozen_mid_trajectory_holds_in_time(cell, cup_plan_path, tmp_path, sig):
    twin = SecureTwin(cell, tmp_path, lockstep=False)
    viewer = SecureClient(cell.viewer, twin.endpoint)
    rrd = tmp_path / "run.rrd"
    proc = None
    try:
        proc = subprocess.Popen(
            executor_cmd(cup_plan_path, cell, twin, ["--rrd", str(rrd), "--stale-ms", "500"]),
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        viewer.state("left")
        assert viewer.wait(
            lambda: (
                viewer.states["left"].mode == P.Mode.TRACKING
                and viewer.states["left"].applied_seq > 300
            ),
            60.0,
        ), viewer.states.get("left")
        sid = viewer.states["left"].session
        t = time.monotonic()
        proc.send_signal(getattr(signal, sig))
        dt, s = _hold_after(viewer, t, sid)
        if sig == "SIGKILL":
            assert s.faults & P.Fault.EXECUTOR_LOST and dt < KILL_HOLD_S, (dt, s)
        else:
            assert s.faults & P.Fault.SETPOINT_TIMEOUT and dt < FREEZE_HOLD_S, (dt, s)
            proc.send_signal(signal.SIGCONT)  # it sees the hold, aborts and closes its file
            _, err = proc.communicate(timeout=30)
            assert proc.returncode == 1, err
            assert "Traceback" not in err, err
            assert _rrd_ok(rrd), "the executor's recording is not readable"
        print(f"{sig}: hold {dt * 1000:.1f} ms after the signal")
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        viewer.close()
        out = twin.stop()
    log = [x for x in twin.applied() if x["arm"] == "left"]
    assert log and {x["session"] for x in log} == {sid}, out
    after = [x for x in log if x["wall"] > t + dt + 0.05]
    assert not after, f"{len(after)} setpoints applied after the hold"


def test_authenticated_run_completes_and_a_killed_twin_aborts_with_a_readable_recording(
    cell, cup_plan_path, tmp_path
):
    """The executor runs a plan end to end on the secure lockstep twin; a second run whose
    twin is SIGKILLed mid-trajectory aborts with one line and a readable recording."""
    twin = SecureTwin(cell, tmp_path, lockstep=True)
    try:
        rrd = tmp_path / "ok.rrd"
        summ = tmp_path / "ok.json"
        p = subprocess.run(
            executor_cmd(cup_plan_path, cell, twin, ["--rrd", str(rrd), "--summary", str(summ)]),
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert p.returncode == 0, p.stdout + p.stderr
        assert json.loads(summ.read_text())["completed"] is True
        assert _rrd_ok(rrd)
        rrd2 = tmp_path / "killed.rrd"
        proc = subprocess.Popen(
            executor_cmd(cup_plan_path, cell, twin, ["--rrd", str(rrd2)]),
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        viewer = SecureClient(cell.viewer, twin.endpoint)
        try:  # mid-trajectory of the second run: a second in
            first = viewer.state("left").session
            assert viewer.wait(
                lambda: (
                    viewer.states["left"].session != first
                    and viewer.states["left"].mode == P.Mode.TRACKING
                    and viewer.states["left"].applied_seq > 500
                ),
                60.0,
            )
        finally:
            viewer.close()
        assert proc.poll() is None, proc.communicate()
        twin.proc.send_signal(signal.SIGKILL)
        t = time.monotonic()
        _, err = proc.communicate(timeout=30)
        dt = time.monotonic() - t
    finally:
        twin.stop()
    assert proc.returncode == 1, err
    assert "Traceback" not in err and ("vanished" in err or "gone" in err or "stale" in err), err
    assert dt < 10.0
    assert _rrd_ok(rrd2), "the recording of the aborted run is not readable"


def test_a_secure_config_that_cannot_be_used_is_one_line(cell, tmp_path, cup_plan_path):
    loose = tmp_path / "loose.txt"
    loose.write_text("executor:pw\n")
    loose.chmod(0o644)
    cfg = tmp_path / "loose.yaml"
    cfg.write_text(f"role: executor\ncredentials: {loose}\n")
    cases = [
        (
            [sys.executable, "-m", "executor", "run", str(cup_plan_path), "--secure", str(cfg)],
            "chmod 600",
        ),
        (
            [sys.executable, "-m", "twin", "serve", "cup", "--secure", str(cell.executor)],
            "needs a robot config",
        ),
        (
            [
                sys.executable,
                "-m",
                "executor.bridges",
                "ur",
                "--arm",
                "left",
                "--robot-ip",
                "127.0.0.1",
            ]
            + ["--secure", str(tmp_path / "missing.yaml")],
            "no such secure config",
        ),
    ]
    for cmd, text in cases:
        p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and text in lines[0], (cmd, p.stderr)


def test_secure_bridge_refuses_strangers_and_a_takeover(cell, tmp_path):
    """The UR bridge (on the ur_rtde fake) with --secure: no session without credentials;
    the owner's setpoints reach servoJ, a second executor's never do."""
    from tests.mocks.bridge_harness import LOADED_BOX, BridgeProcess, kill_tree

    extra = ["--gripper", "none", "--secure", str(cell.robot), *LOADED_BOX]  # 0.5 s timeout
    bridge = BridgeProcess("left", tmp_path, extra=extra)
    owner = other = None
    try:
        assert "authenticated" in bridge.first_line
        with pytest.raises(zenoh.ZError):
            open_session(connect=[bridge.endpoint], connect_timeout_ms=1500)
        owner = SecureClient(cell.executor, bridge.endpoint)
        other = SecureClient(cell.executor, bridge.endpoint)
        owner.declare_executor()
        s0 = owner.state("left")
        q = s0.q.copy()
        dq = np.r_[2e-4, np.zeros(5)]
        start = time.monotonic()
        for seq in range(1, 301):
            q = q + dq
            owner.servo("left", 5, seq, s0.t + 0.002 * seq, q)
            if seq > 10:
                other.servo("left", 6, seq, s0.t + 0.002 * seq, q + 0.004)
            time.sleep(max(0.0, start + 0.002 * seq - time.monotonic()))
        owner.servo("left", 5, 301, s0.t + 0.602, q, P.SERVO_END)
        assert owner.wait(lambda: owner.states["left"].applied_seq == 301, 10.0)
        s = owner.state("left")
        assert s.session == 5 and s.faults == 0 and s.foreign_faults == P.Fault.FOREIGN, s
        assert s.dropped == 290, s
    finally:
        for c in (owner, other):
            if c is not None:
                c.close()
        log = bridge.call_log()
        kill_tree([bridge])
    targets = np.array([c.args[0] for c in log.of("servoJ")])
    assert len(targets) > 100
    assert np.all(np.abs(targets[:, 1:] - s0.q[1:]) < 1e-9), "a foreign setpoint reached servoJ"
