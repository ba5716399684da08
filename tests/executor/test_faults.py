"""Fault injection on a secure cell (issues 17 and 30), run against the twin server and the
UR bridge alike (the bridge on the ur_rtde fake, realtime priority as in production): the
robot side behind TLS-less user/password authentication and the cell's ACL, on loopback (peer
mode, scouting off), with the real executor (`python -m executor run --secure`), bare
authenticated clients and a hand-built hostile client.

Each fault states its hold time and is checked against what the robot side applied (the
twin's `--applied-log`, the fake's servoJ calls): nothing invalid or foreign is ever applied,
dropped counts are exact, and the robot side's audit log (`--audit`) has one line per
refused peer, denied message, dropped message and hold. The rules themselves are tested
exactly on a fake clock in tests/link/test_arm_core.py.
"""

import dataclasses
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
from link.secure import load_secure
from link.zenoh_cfg import open_session
from tests.mocks.secure_cell import SecureClient, hostile_messages, write_cell_configs

HERE = Path(__file__).resolve().parent

REPO = HERE.parent.parent
RERUN = Path(sys.executable).parent / "rerun"
KILL_HOLD_S = 0.5  #: stated: a killed executor's token goes within ms (+4 ms grace); slack
FREEZE_HOLD_S = 1.0  #: stated: a frozen executor is noticed within the lease (1 s); here
#: the setpoint timeout (0.5 s here, for a loaded test box) holds first
N_HOSTILE = 10_000
N_RAW = 200  #: messages of the hand-built hostile client
KINDS = ["twin", "bridge"]


def _is_peer(line: str, zid: str) -> bool:
    """The audit line names the peer with this Zenoh id (first 8 hex; Zenoh's log may print
    an id without its leading zeros, so they are compared without them)."""
    tok = line.split("peer=", 1)[-1].split(" ", 1)[0]
    return len(tok) >= 6 and tok.lstrip("0")[:6] == zid.lstrip("0")[:6]


def _audit_lines(path: Path, kind: str, want: int | None = None, timeout: float = 5.0):
    """The audit lines of a kind (waits, bounded, until there are `want`)."""
    deadline = time.monotonic() + timeout
    while True:
        text = path.read_text() if path.exists() else ""
        got = [x for x in text.splitlines() if x.split(" ")[1:2] == [kind]]
        if want is None or len(got) >= want or time.monotonic() > deadline:
            return got
        time.sleep(0.05)


class SecureTwin:
    """`python -m twin serve cup --secure robot.yaml --applied-log ... --audit ...` on a
    fresh port."""

    kind = "twin"

    def __init__(self, cfg, tmp: Path, lockstep: bool = False, q0=None):
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.endpoints = [self.endpoint]
        stamp = time.monotonic_ns()
        self.applied_path = tmp / f"applied-{stamp}.jsonl"
        self.audit_path = tmp / f"audit-twin-{stamp}.log"
        cmd = [sys.executable, "-m", "twin", "serve", "cup", "--listen", self.endpoint]
        cmd += ["--lockstep"] if lockstep else ["--realtime", "--setpoint-timeout", "0.5"]
        cmd += ["--secure", str(cfg.robot), "--applied-log", str(self.applied_path)]
        cmd += ["--audit", str(self.audit_path)]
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
        self.out = self.proc.stdout.read() if self.proc.stdout else ""
        return self.out

    def applied(self, arm: str = "left") -> list[dict]:
        log = [json.loads(x) for x in self.applied_path.read_text().splitlines()]
        return [x for x in log if x["arm"] == arm]

    def applied_q(self, arm: str = "left") -> np.ndarray:
        return np.array([x["q"] for x in self.applied(arm)]).reshape(-1, 6)

    def applied_times(self, arm: str = "left") -> np.ndarray:
        return np.array([x["wall"] for x in self.applied(arm)])

    def dropped_said(self, foreign: int, owners: int = 0) -> bool:
        """The stop line's count of foreign drops (left arm)."""
        return f"foreign {{'left': {foreign}," in self.out


class SecureBridges:
    """One UR bridge per arm on the ur_rtde fake (tests.mocks.fake_bridge) with --secure
    and --audit: SCHED_FIFO where permitted, nice -10 (as on a robot PC)."""

    kind = "bridge"

    def __init__(self, cfg, tmp: Path, arms=("left",), q0=None):
        from tests.mocks.bridge_harness import LOADED_BOX, BridgeProcess

        self.bridges = {}
        self.logs = {}
        stamp = time.monotonic_ns()
        self.audit_path = tmp / f"audit-left-{stamp}.log"
        try:
            for a in arms:
                fake = {"q0": list(q0[a])} if q0 is not None else None
                audit = tmp / f"audit-{a}-{stamp}.log"
                extra = ["--gripper", "none", "--secure", str(cfg.robot), "--audit", str(audit)]
                self.bridges[a] = BridgeProcess(a, tmp, fake=fake, extra=[*extra, *LOADED_BOX])
        except BaseException:
            self.stop()
            raise
        self.endpoints = [b.endpoint for b in self.bridges.values()]
        self.endpoint = self.bridges[arms[0]].endpoint
        self.first_line = self.bridges[arms[0]].first_line

    def stop(self) -> str:
        from tests.mocks.bridge_harness import kill_tree

        try:
            for a, b in self.bridges.items():
                self.logs[a] = b.call_log()  # SIGTERM, wait, read the fake's calls
        finally:
            kill_tree(list(self.bridges.values()))
        self.out = "".join(getattr(b, "stderr", "") for b in self.bridges.values())
        return self.out

    def applied_q(self, arm: str = "left") -> np.ndarray:
        return np.array([c.args[0] for c in self.logs[arm].of("servoJ")]).reshape(-1, 6)

    def applied_times(self, arm: str = "left") -> np.ndarray:
        return np.array(self.logs[arm].times("servoJ"))

    def dropped_said(self, foreign: int, owners: int = 0) -> bool:
        """The stop line's count of drops: the foreign ones and the owner's invalid ones."""
        return f"dropped {foreign + owners}," in self.out


def robot_side(kind, cfg, tmp, **kw):
    return (SecureTwin if kind == "twin" else SecureBridges)(cfg, tmp, **kw)


def executor_cmd(plan, cfg, robot, extra=()):
    cmd = [sys.executable, "-m", "executor", "run", str(plan)]
    for e in robot.endpoints:
        cmd += ["--connect", e]
    if robot.kind == "bridge":  # the fake's first-order lag on a busy box (bridge_harness)
        cmd += ["--track-err", "0.3"]
    return cmd + ["--secure", str(cfg.executor), "--quiet", *extra]


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    return write_cell_configs(tmp_path_factory.mktemp("cell"))


def _rrd_ok(path: Path) -> bool:
    p = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True)
    return p.returncode == 0 and path.stat().st_size > 0


def _refused(cfg, endpoint, user=None, password=None):
    """An executor-side session that the robot must refuse (fast: exit_on_failure)."""
    sc = load_secure(cfg.executor)
    sc = dataclasses.replace(sc, user=user or sc.user, password=password or sc.password)
    with pytest.raises(zenoh.ZError):
        zenoh.open(sc.zenoh_config(connect=[endpoint], connect_timeout_ms=600))


def raw_hostile_client(cfg, endpoint):
    """A hand-built hostile client: the viewer's credentials on a Zenoh session in client
    mode, which sends every put to the robot side whether or not a subscriber there
    matches (a peer, like every standard client here, sends only where one does)."""
    sc = load_secure(cfg.viewer)
    zc = sc.zenoh_config(connect=[endpoint], connect_timeout_ms=3000)
    zc.insert_json5("mode", json.dumps("client"))
    return zenoh.open(zc)


@pytest.mark.parametrize("kind", KINDS)
def test_credentials_and_acl_refuse_strangers_and_viewers(cell, tmp_path, kind):
    """No credentials, an unknown user, a wrong password: no session, fast. A viewer:
    watches, queries, but its commands and executor token never reach the arm; a
    hand-built client with its credentials that sends commands anyway has every one denied
    by the robot side's ACL. Each refusal and each denied message is one audit line."""
    robot = robot_side(kind, cell, tmp_path)
    try:
        assert "tcp/127.0.0.1" in robot.first_line and "user/password (executor, viewer)" in (
            robot.first_line
        )
        t = time.monotonic()
        with pytest.raises(zenoh.ZError):
            open_session(connect=[robot.endpoint], connect_timeout_ms=600)
        _refused(cell, robot.endpoint, user="mallory")
        _refused(cell, robot.endpoint, password="not-the-password")
        assert time.monotonic() - t < 6.0
        v = SecureClient(cell.viewer, robot.endpoint)
        raw = None
        try:
            s0 = v.state("left")
            replies = list(v.session.get("bicell/left/info", timeout=5.0))
            assert replies and replies[0].ok is not None  # a viewer may query
            v.declare_executor()
            vz = str(v.session.zid())[:8]
            for k in range(1, 200):
                v.servo("left", 4242, k, s0.t + 0.002 * k, s0.q + np.r_[0.002 * k, 0, 0, 0, 0, 0])
                time.sleep(0.001)
            v.put("left", "hold", P.encode_hold(0, "viewer"))
            raw = raw_hostile_client(cell, robot.endpoint)
            zid = str(raw.zid())[:8]
            for k in range(1, N_RAW + 1):
                sp = P.Servo(5151, k, s0.t + 0.002 * k, s0.q, np.zeros(6))
                raw.put("bicell/left/servo", P.encode_servo(sp))
            raw.put("bicell/left/hold", P.encode_hold(0, "hostile"))
            raw.put("bicell/left/gripper", b'{"v": 1, "id": 1, "cmd": "open", "session": 5151}')
            # bounded wait for the robot side's audit to catch up (the final count is read
            # once it has stopped and flushed: on a loaded machine its log reader may lag)
            _audit_lines(robot.audit_path, "acl-denied", N_RAW + 3, timeout=15.0)
            deadline = time.monotonic() + 10.0  # and the viewer's token's line
            while time.monotonic() < deadline and not any(
                _is_peer(x, vz) for x in _audit_lines(robot.audit_path, "acl-denied")
            ):
                time.sleep(0.1)
            time.sleep(0.3)
            s = v.state("left")
            assert s.received == 0 and s.mode == P.Mode.IDLE and s.session == 0, s
            assert np.max(np.abs(s.q - s0.q)) < 1e-3
        finally:
            if raw is not None:
                raw.close()
            v.close()
    finally:
        out = robot.stop()
    assert len(robot.applied_q()) == 0, out
    denied = [x for x in _audit_lines(robot.audit_path, "acl-denied") if _is_peer(x, zid)]
    assert len(denied) == N_RAW + 2, (len(denied), out)  # every one of them, exactly
    refused = _audit_lines(robot.audit_path, "auth-refused")
    for why in ("no credentials", "unknown user", "wrong password"):
        assert any(x.endswith(f"why={why}") and "peer=tcp/127.0.0.1:" in x for x in refused), (
            why,
            refused,
        )
    assert any(_is_peer(x, vz) for x in _audit_lines(robot.audit_path, "acl-denied")), (
        "the viewer's executor token was not denied",
        _audit_lines(robot.audit_path, "acl-denied")[:3],
    )
    assert any(_is_peer(x, vz) for x in _audit_lines(robot.audit_path, "connected"))
    print(f"{kind}: audit {len(refused)} refused, {len(denied)} denied of the raw client")


@pytest.mark.parametrize("kind", KINDS)
def test_hostile_traffic_and_a_takeover_never_touch_the_owners_session(cell, tmp_path, kind):
    """An executor streams (holding its start q) while 10,000 hostile messages and a second
    executor's setpoints arrive: the owner completes with no fault, every one of them is
    dropped and counted (in the state and one audit line each), none is applied; then one
    invalid setpoint of the owner holds (audited with its cause)."""
    rng = np.random.default_rng(17)
    robot = robot_side(kind, cell, tmp_path)
    owner = other = None
    try:
        owner = SecureClient(cell.executor, robot.endpoint)
        other = SecureClient(cell.executor, robot.endpoint)  # a second executor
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
        foreign = _audit_lines(robot.audit_path, "foreign", n_bad, timeout=10.0)
    finally:
        for c in (owner, other):
            if c is not None:
                c.close()
        out = robot.stop()
    q = robot.applied_q()
    assert len(q) > n_own // 2 and np.all(q == q0), "a setpoint other than the owner's was applied"
    if kind == "twin":  # the twin's log names each applied setpoint's session and seq
        log = robot.applied()
        sessions = {x["session"] for x in log}
        assert sessions == {s_old, s_own, s_bad}, (sessions, out)
        assert sum(x["session"] == s_own for x in log) <= n_own + 1
        assert max(x["seq"] for x in log if x["session"] == s_bad) < 20  # the bad one: never
    assert robot.dropped_said(N_HOSTILE + n_take, 1), out
    assert len(foreign) == n_bad, (len(foreign), n_bad)  # one audit line per dropped message
    assert sum(f"peer=session {s_take} " in x for x in foreign) == n_take
    invalid = _audit_lines(robot.audit_path, "invalid")
    holds = _audit_lines(robot.audit_path, "hold")
    assert len(invalid) == 1 and "step 0.3000 rad" in invalid[0], invalid
    assert [f"peer=session {s_bad} " in x and "violation" in x for x in holds] == [True], holds
    assert len(_audit_lines(robot.audit_path, "end")) == 2  # s_old's and s_own's END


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


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("sig", ["SIGKILL", "SIGSTOP"])
def test_executor_killed_or_frozen_mid_trajectory_holds_in_time(
    cell, cup_plan_path, tmp_path, sig, kind
):
    from planner.plan import read_plan

    q0 = read_plan(cup_plan_path).q_start if kind == "bridge" else None
    robot = robot_side(
        kind, cell, tmp_path, **({"arms": ("left", "right"), "q0": q0} if q0 else {})
    )
    viewer = SecureClient(cell.viewer, robot.endpoint)
    rrd = tmp_path / "run.rrd"
    proc = None
    try:
        proc = subprocess.Popen(
            executor_cmd(cup_plan_path, cell, robot, ["--rrd", str(rrd), "--stale-ms", "500"]),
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
        ), (viewer.states.get("left"), proc.poll())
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
        cause = "EXECUTOR_LOST" if sig == "SIGKILL" else "SETPOINT_TIMEOUT"
        holds = [x for x in _audit_lines(robot.audit_path, "hold", 1) if "why=left: " in x]
        print(f"{kind} {sig}: hold {dt * 1000:.1f} ms after the signal")
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        viewer.close()
        out = robot.stop()
    assert [f"peer=session {sid} " in x and cause in x for x in holds] == [True], (holds, out)
    t_applied = robot.applied_times()
    # the robot side was past setpoint 300 when the signal came (the wait above): the twin
    # logs the seq of each applied setpoint (a backlog drained under load skips some, which
    # are then not applied, so their count can be lower); the bridge's fake logs servoJ calls
    if kind == "twin":
        assert max(x["seq"] for x in robot.applied()) > 300, out
    else:
        assert len(t_applied) > 300, out
    after = t_applied[t_applied > t + dt + 0.05]
    assert not len(after), f"{len(after)} setpoints applied after the hold"
    if kind == "twin":
        assert {x["session"] for x in robot.applied()} == {sid}, out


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


def _private(path: Path, text: str, mode: int = 0o600) -> Path:
    path.write_text(text)
    path.chmod(mode)
    return path


def test_a_secure_config_that_cannot_be_used_is_one_line(cell, tmp_path, cup_plan_path):
    """Each command refuses, with one line and exit 2 before anything listens or connects,
    a config that asks for less than it says: a readable credentials file or private key,
    an empty tls block, a users file with a user the ACL does not name, a config of the
    wrong role or none at all."""
    loose = _private(tmp_path / "loose.txt", "executor:pw\n", 0o644)
    cfg = tmp_path / "loose.yaml"
    cfg.write_text(f"role: executor\ncredentials: {loose}\n")
    users = (cell.folder / "credentials" / "users.txt").read_text()
    mallory = _private(tmp_path / "users.txt", users + "mallory:secret-secret\n")
    extra_user = tmp_path / "extra.yaml"
    extra_user.write_text(f"role: robot\nusers: {mallory}\n")
    empty_tls = tmp_path / "empty_tls.yaml"
    empty_tls.write_text(cell.robot.read_text() + "tls:\n")
    ca = _private(tmp_path / "ca.pem", "-")
    key = _private(tmp_path / "executor.key", "-", 0o644)
    loose_key = tmp_path / "loose_key.yaml"
    loose_key.write_text(
        cell.executor.read_text()
        + f"tls:\n  root_ca_certificate: {ca}\n  certificate: {ca}\n  private_key: {key}\n"
    )
    run = [sys.executable, "-m", "executor", "run", str(cup_plan_path), "--secure"]
    serve = [sys.executable, "-m", "twin", "serve", "cup", "--secure"]
    bridge = [sys.executable, "-m", "executor.bridges", "ur", "--arm", "left"]
    bridge += ["--robot-ip", "127.0.0.1", "--secure"]
    cases = [
        (run + [str(cfg)], "chmod 600"),
        (run + [str(loose_key)], "lets group or others read the private key: chmod 600"),
        (serve + [str(cell.executor)], "needs a robot config"),
        (serve + [str(empty_tls)], "'tls' is empty"),
        (serve + [str(cell.robot), "--audit", str(tmp_path)], "cannot write the audit log"),
        (bridge + [str(extra_user)], "user 'mallory' is not one the cell's ACL names"),
        (bridge + [str(tmp_path / "missing.yaml")], "no such secure config"),
    ]
    for cmd, text in cases:
        p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and text in lines[0], (cmd, p.stderr)
