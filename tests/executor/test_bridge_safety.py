"""Safety in the UR bridge, on the ur_rtde fake over Zenoh (loopback, scouting off).

Each trigger (a setpoint violation, setpoints stopping for 20 ms, the executor's liveliness
gone, a protective stop) must lead to servoStop within its stated time and no servoJ after
it until a fresh session; a protective stop reaches the executor and aborts its run;
a dry run never calls servoJ.
"""

import json
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from link import protocol as P
from link.robot_side import RtPriority
from planner.plan import read_plan, write_plan
from tests.mocks.bridge_harness import (
    LOADED_BOX,
    REPO,
    BridgeProcess,
    RawClient,
    kill_tree,
    run_executor,
    stream,
)

HERE = Path(__file__).resolve().parent

EVENT_STOP_S = 0.02  #: [s] stated: servoStop within one period of a violation / loss / stop;
#: asserted with slack for a loaded test box (measured ~2-4 ms)
TIMEOUT_S = 0.02  #: [s] the bridge's default setpoint timeout
TIMEOUT_SLACK_S = 0.02  #: [s] allowed beyond it (one period + scheduling)


def _fresh(c: RawClient, starts: list, arm="left"):
    """Measured q and t for a new session; notes when it starts."""
    time.sleep(0.05)
    s = c.state(arm)
    starts.append(time.monotonic())
    return s.q.copy(), s.t


def _wait_hold(c, session, bit, what):
    ok = c.wait(
        lambda: (
            c.states["left"].session == session
            and c.states["left"].mode == P.Mode.HOLD
            and c.states["left"].faults & bit
        ),
        5.0,
    )
    assert ok, f"{what}: no HOLD with {bit!r}: {c.states['left']}"


def test_each_trigger_servostops_in_time_and_no_servoj_follows(tmp_path):
    """Violations, the executor's token gone (and the setpoint timeout, below): the
    bridge here has a 0.5 s setpoint timeout so that a descheduled test process cannot end
    a session before its trigger; the exact timeout rule is tested on a fake clock
    (tests/link/test_arm_core.py) and the 20 ms default over the wire below."""
    bridge = BridgeProcess("left", tmp_path, extra=["--gripper", "none", *LOADED_BOX])
    c = None
    events = []  # (name, trigger time, bad q or None)
    starts = []  # when each session began streaming
    try:
        c = RawClient([bridge.endpoint])
        c.declare_executor()
        dq = np.array([0.4 * 0.002, 0, 0, 0, 0, 0])  # 0.4 rad/s pan

        # 1. violations: each dropped setpoint ends the session (HOLD), never applied
        bad = {
            "STEP_TOO_BIG": lambda q: q + np.array([0.3, 0, 0, 0, 0, 0]),
            "JOINT_LIMIT": lambda q: np.r_[q[:2], 3.3, q[3:]],
        }
        sid = 100
        for name, make_bad in bad.items():
            sid += 1
            q0, t0 = _fresh(c, starts)
            q, seq, _ = stream(c, "left", sid, q0, t0, 100, dq)
            qb = make_bad(q)
            t_bad = c.servo("left", sid, seq + 1, t0 + (seq + 1) * 0.002, qb)
            stream(c, "left", sid, q, t0, 20, dq, seq0=seq + 2)  # ignored after the hold
            _wait_hold(c, sid, P.Fault[name], name)
            events.append((name, t_bad, qb))
        for name, mangle in (
            ("NOT_FINITE", lambda b: b[:24] + struct.pack("<d", float("nan")) + b[32:]),
            ("SEQ_ORDER", None),
            ("BAD_SIZE", lambda b: b[:-8]),
        ):
            sid += 1
            q0, t0 = _fresh(c, starts)
            q, seq, _ = stream(c, "left", sid, q0, t0, 100, dq)
            if mangle is None:  # seq repeated
                buf = P.encode_servo(P.Servo(sid, seq, t0 + seq * 0.002, q + dq, np.zeros(6)))
            else:
                buf = mangle(P.encode_servo(P.Servo(sid, seq + 1, t0, q, np.zeros(6))))
            t_bad = c.put_servo("left", buf)
            _wait_hold(c, sid, P.Fault[name], name)
            events.append((name, t_bad, None))

        # 2. the executor's liveliness goes while setpoints keep coming
        sid += 1
        q0, t0 = _fresh(c, starts)
        q, seq, _ = stream(c, "left", sid, q0, t0, 100, dq)
        t_lost = c.undeclare_executor()
        stream(c, "left", sid, q, t0, 50, dq, seq0=seq + 1)
        _wait_hold(c, sid, P.Fault.EXECUTOR_LOST, "executor lost")
        events.append(("EXECUTOR_LOST", t_lost, None))
        time.sleep(0.1)
    finally:
        if c is not None:
            c.close()
        log = bridge.call_log()
        kill_tree([bridge])

    servoj = log.of("servoJ")
    t_sj = np.array([x.t for x in servoj])
    q_sj = np.array([x.args[0] for x in servoj])
    stops = np.array(log.times("servoStop"))
    assert len(starts) == len(events)
    ends = starts[1:] + [np.inf]
    report = []
    for (name, t_ev, qb), t_next in zip(events, ends, strict=True):
        after = stops[stops > t_ev]
        assert after.size, f"{name}: no servoStop"
        delay = after[0] - t_ev
        report.append(f"{name} {delay * 1000:.1f} ms")
        assert delay <= EVENT_STOP_S, f"{name}: servoStop {delay * 1000:.1f} ms after"
        # nothing between that servoStop and the next session's first setpoint
        window = (t_sj > after[0]) & (t_sj < t_next)
        assert not window.any(), f"{name}: {window.sum()} servoJ after servoStop"
        if qb is not None:
            assert not np.any(np.all(np.abs(q_sj - qb) < 1e-9, axis=1)), f"{name} applied"
    print("servoStop after: " + ", ".join(report))
    assert "holds:" in bridge.stderr and "violation" in bridge.stderr


def test_setpoints_stopping_for_20_ms_servostop_in_time(tmp_path):
    """The default 20 ms timeout over the wire, measured from the last setpoint of a stream
    the bridge followed to its end. A try in which this test process itself stalled for more
    than the timeout mid-stream (a loaded virtual machine stalls processes for 10-200 ms, at
    any priority) lets the bridge hold before the stream's end: it says nothing about the
    timeout and is repeated (up to 5 tries; one whose sends never paused 10 ms ends them)."""
    bridge = BridgeProcess("left", tmp_path, extra=["--gripper", "none"])
    c = None
    tries = []  # (first send, last send, max send gap, session)
    # the stream stands for the executor, which runs SCHED_FIFO where permitted (as the
    # bridge does): at normal priority it lost the CPU to the bridge for 10-40 ms in every try
    prio = None
    try:
        c = RawClient([bridge.endpoint])
        prio = RtPriority().raise_()
        c.declare_executor()
        dq = np.array([0.4 * 0.002, 0, 0, 0, 0, 0])
        for sid in range(201, 206):
            q0, t0 = _fresh(c, [])
            sends = []
            _, _, t_last = stream(c, "left", sid, q0, t0, 150, dq, sends=sends)
            _wait_hold(c, sid, P.Fault.SETPOINT_TIMEOUT, "timeout")
            tries.append((sends[0], t_last, float(np.max(np.diff(sends))), sid))
            if tries[-1][2] < 0.01:
                break
    finally:
        if prio is not None:
            prio.restore()
        if c is not None:
            c.close()
        log = bridge.call_log()
        kill_tree([bridge])
    stops = np.array(log.times("servoStop"))
    # the bridge followed the stream to its end: no servoStop between its first and last send
    followed = [tr for tr in tries if not ((stops > tr[0]) & (stops <= tr[1])).any()]
    assert followed, f"the bridge held mid-stream in every try (the sender stalled): {tries}"
    _, t_last, gap, sid = followed[-1]
    delay = stops[stops > t_last][0] - t_last
    print(
        f"SETPOINT_TIMEOUT: servoStop {delay * 1000:.1f} ms after the last setpoint "
        f"(session {sid}, longest pause between sends {gap * 1000:.1f} ms)"
    )
    assert TIMEOUT_S <= delay <= TIMEOUT_S + TIMEOUT_SLACK_S, f"{delay:.4f} s"
    t_sj = np.array(log.times("servoJ"))
    assert not ((t_sj > stops[stops > t_last][0]) & (t_sj < t_last + 1.0)).any()


def test_protective_stop_reaches_the_executor_and_aborts(cup_plan_path, tmp_path):
    plan = read_plan(cup_plan_path)
    n_stop = 600  # the fake stops the arm at the 600th servoJ (1.2 s into the run)
    left = right = None
    try:
        left = BridgeProcess(
            "left",
            tmp_path,
            fake={"q0": plan.q_start["left"].tolist(), "protective_stop_after": n_stop},
            extra=["--gripper", "none", *LOADED_BOX],
        )
        right = BridgeProcess(
            "right",
            tmp_path,
            fake={"q0": plan.q_start["right"].tolist()},
            extra=["--gripper", "none", *LOADED_BOX],
        )
        p, m = run_executor(cup_plan_path, [left, right], tmp_path)
        log = left.call_log()
        right.stop()
    finally:
        kill_tree([b for b in (left, right) if b is not None])
    assert p.returncode == 1, p.stdout + p.stderr
    assert "robot 'left' reports mode FAULT, faults ROBOT_STOP" in p.stderr, p.stderr
    assert not m["completed"]
    sj = log.times("servoJ")
    assert len(sj) == n_stop, f"{len(sj)} servoJ: the bridge kept streaming after the stop"
    t_stop = log.first("servoStop").t
    delay = t_stop - sj[-1]
    print(f"protective stop -> servoStop {delay * 1000:.1f} ms")
    assert 0 < delay <= EVENT_STOP_S
    assert "robot stop (protective stop)" in left.stderr


def test_dry_run_never_calls_servoj(cup_plan_path, tmp_path):
    plan = read_plan(cup_plan_path)
    plan.phases = plan.phases[:4]  # to the pick: move, approach, grip, lift
    path = write_plan(plan, tmp_path / "short.json")
    bridges = []
    try:
        for arm in ("left", "right"):
            fake = {"q0": plan.q_start[arm].tolist()}
            bridges.append(BridgeProcess(arm, tmp_path, fake, ["--dry-run", *LOADED_BOX]))
        assert "(dry run)" in bridges[0].first_line
        p, m = run_executor(path, bridges, tmp_path)
        logs = [b.call_log() for b in bridges]
    finally:
        kill_tree(bridges)
    assert p.returncode == 0, p.stdout + p.stderr
    for log in logs:
        names = log.names()
        assert "RTDEReceiveInterface" in names
        assert "RTDEControlInterface" not in names and "servoJ" not in names, names
    # the state echoes the setpoints: no tracking error at all
    assert max(m["max_track_err_rad"].values()) < 1e-9, m["max_track_err_rad"]


def _bridge_cli(args, env_fake=None, timeout=30, fake=False):
    """The bridge's command line (fake: with the ur_rtde fake injected, fake_bridge.py)."""
    from tests.mocks.bridge_harness import FAKE_BRIDGE
    from tests.mocks.fake_rtde import env_for

    entry = FAKE_BRIDGE if fake else ["-m", "executor.bridges"]
    cmd = [sys.executable, *entry, "ur", "--arm", "left"] + args
    env = env_for(Path("/dev/null"), **(env_fake or {}))
    t = time.monotonic()
    p = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
    return p, time.monotonic() - t


@pytest.mark.parametrize(
    "args, fake, rc, text",
    [
        (["--rtde-port", "{closed}"], None, 3, "RTDE port {closed} not open (connection refused)"),
        (["--gripper", "none"], {"fail": "remote_off"}, 3, "Remote"),
        (["--gripper", "none"], {"fail": "refused"}, 3, "refused"),
        (["--gripper", "none"], {"fail": "unreachable"}, 3, "no answer"),
        (
            ["--gripper-port", "{closed}"],
            {},
            3,
            "cannot reach the Robotiq URCap at 127.0.0.1:{closed}",
        ),
        (["--lookahead", "0.5"], None, 2, "lookahead 0.5 s outside [0.03, 0.2]"),
    ],
    ids=["closed-port", "remote-off", "rtde-refused", "rtde-timeout", "no-urcap", "bad-lookahead"],
)
def test_connection_errors_are_one_line_and_fast(args, fake, rc, text):
    from tests.mocks.bridge_harness import free_port

    closed = str(free_port())
    args = [closed if a == "{closed}" else a for a in args] + ["--robot-ip", "127.0.0.1"]
    p, dt = _bridge_cli(args, fake, fake=fake is not None)
    assert p.returncode == rc, p.stdout + p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), p.stderr
    assert text.replace("{closed}", closed) in lines[0], lines[0]
    assert dt < 10.0, f"took {dt:.1f} s"


def test_missing_ur_rtde_is_a_clear_error():
    """Past the TCP pre-check, without the [ur] extra: one line naming the install."""
    import socket

    try:
        import rtde_control  # noqa: F401

        pytest.skip("ur_rtde is installed here")
    except ImportError:
        pass
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        port = srv.getsockname()[1]
        p, _ = _bridge_cli(["--robot-ip", "127.0.0.1", "--rtde-port", str(port)])
    assert p.returncode == 3 and "pip install -e '.[ur]'" in p.stderr, p.stderr


def test_info_says_bridge_and_dry_run(tmp_path):
    bridge = BridgeProcess("right", tmp_path, extra=["--dry-run", "--lookahead", "0.05"])
    try:
        from link.zenoh_cfg import open_session

        s = open_session(connect=[bridge.endpoint], connect_timeout_ms=10000)
        diag = []
        sub = s.declare_subscriber("bicell/right/ur", lambda x: diag.append(x.payload.to_bytes()))
        try:
            replies = list(s.get("bicell/right/info", timeout=5.0))
            info = json.loads(replies[0].ok.payload.to_bytes())
            deadline = time.monotonic() + 5.0
            while not diag and time.monotonic() < deadline:
                time.sleep(0.02)
        finally:
            sub.undeclare()
            s.close()
    finally:
        bridge.stop()
        kill_tree([bridge])
    assert info["clock"] == "realtime" and info["arm"] == "right"
    assert info["extra"]["dry_run"] is True and info["extra"]["lookahead_s"] == 0.05
    assert "dry run" in info["model"]
    d = json.loads(diag[0])  # the 10 Hz diagnostics the state has no room for
    assert d["dry_run"] is True and len(d["tcp_pose"]) == 6 and d["safety_mode"] == 1
