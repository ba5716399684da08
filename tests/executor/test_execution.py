"""The executor against the twin server, both real processes over Zenoh on loopback."""

import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from planner.plan import read_plan, write_plan
from tests.executor.exec_helpers import REPO, TwinProcess

EXEC = [sys.executable, "-m", "executor"]


def _entities(rrd) -> dict:
    from rerun.chunk import RrdReader

    out = {}
    for c in RrdReader(str(rrd)).stream().to_chunks():
        out[c.entity_path] = out.get(c.entity_path, 0) + c.num_rows
    return out


def _measured_rows(rrd, arm="left") -> np.ndarray:
    from rerun.chunk import RrdReader

    qs = []
    for c in RrdReader(str(rrd)).stream().to_chunks():
        if c.entity_path == f"/joints/{arm}/measured":
            rb = c.to_record_batch()
            qs += rb.column("Scalars:scalars").to_pylist()
    return np.array(qs)


def test_cup_handover_lockstep_end_to_end(cup_handover_plan_path, twin_lockstep, tmp_path):
    """grasp -> handover -> regrasp -> place on cup's target, over Zenoh, recorded."""
    rrd, summ = tmp_path / "rec.rrd", tmp_path / "summary.json"
    cmd = EXEC + ["run", str(cup_handover_plan_path), "--connect", twin_lockstep.endpoint]
    cmd += ["--rrd", str(rrd), "--summary", str(summ), "--quiet"]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "completed" in p.stdout
    m = json.loads(summ.read_text())
    assert m["clock"] == "lockstep" and m["completed"] and not m["dropped"]
    assert m["goal"] == "task target"
    assert m["final_pos_err_m"] < 0.02 and m["final_angle_err_deg"] < 15.0, m
    assert m["exec_success"] is True
    assert m["dropped_messages"] == {"left": 0, "right": 0}
    plan = read_plan(cup_handover_plan_path)
    ents = _entities(rrd)
    expected = [
        "/world/static/table_1",
        "/world/target",
        "/world/bodies/object",
        "/world/bodies/left.wrist_3_link",
        "/world/bodies/right.gripper.finger_left",
        "/world/plan/left/tcp",
        "/world/plan/right/tcp",
        "/planner/candidates/pk",
        "/planner/energies/e",
        "/events",
    ]
    for a in ("left", "right"):
        expected += [f"/joints/{a}/{k}" for k in ("planned", "commanded", "measured")]
        expected += [f"/tracking/{a}/error", f"/gripper/{a}/width"]
    missing = [e for e in expected if e not in ents]
    assert not missing, f"missing {missing}; have {sorted(ents)[:40]}"
    assert ents["/joints/left/measured"] == m["ticks"]
    assert ents["/world/bodies/object"] >= m["ticks"] // 10 - 2
    assert ents["/events"] >= 2 + 4  # start, end and the four gripper events
    for a in ("left", "right"):
        np.testing.assert_allclose(_measured_rows(rrd, a)[-1], plan.q_end()[a], atol=0.01)


def test_refuses_wrong_start(cup_plan_path, twin_lockstep, tmp_path):
    plan = read_plan(cup_plan_path)
    plan.q_start["left"] = plan.q_start["left"] + np.array([0, 0, 0, 0, 0, 0.05])
    plan.phases = plan.phases[:1]
    plan.phases[0].q["left"] = plan.phases[0].q["left"] + np.array([0, 0, 0, 0, 0, 0.05])
    path = write_plan(plan, tmp_path / "shifted.json")
    cmd = EXEC + ["run", str(path), "--connect", twin_lockstep.endpoint, "--quiet", "--no-rrd"]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 3, p.stdout + p.stderr
    assert "refusing to start: 'left' is 0.05" in p.stderr


def test_no_robot_is_a_clear_error(cup_plan_path):
    from tests.executor.exec_helpers import free_port

    cmd = EXEC + [
        "run",
        str(cup_plan_path),
        "--connect",
        f"tcp/127.0.0.1:{free_port()}",
        "--no-rrd",
    ]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 3
    assert "cannot reach the robot side" in p.stderr and "Traceback" not in p.stderr


def test_twin_killed_mid_run_aborts_fast(cup_plan_path, tmp_path):
    twin = TwinProcess(lockstep=True)
    rrd, summ = tmp_path / "rec.rrd", tmp_path / "summary.json"
    cmd = EXEC + ["run", str(cup_plan_path), "--connect", twin.endpoint]
    cmd += ["--rrd", str(rrd), "--summary", str(summ)]
    ex = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watchdog = threading.Timer(150, ex.kill)
    watchdog.start()
    try:
        t_kill = None
        for line in ex.stderr:  # progress lines come every 2 s of stream time
            if "[" in line and "%]" in line:
                t_kill = twin.kill()
                break
        assert t_kill is not None, "the executor never showed progress"
        err = ex.stderr.read()
        rc = ex.wait(60)
    finally:
        watchdog.cancel()
        twin.stop()
    assert rc == 1, err
    assert "ABORTED: robot 'left' vanished" in err or "ABORTED: robot 'right' vanished" in err
    m = json.loads(summ.read_text())
    latency = m["abort_wall"] - t_kill
    print(f"abort {latency * 1000:.1f} ms after the twin died: {m['reason']}")
    assert 0 <= latency < 0.1, f"abort {latency * 1000:.1f} ms after the twin died"
    assert not m["completed"]
    # the recording is complete: footer written, rows up to the abort
    from rerun.chunk import RrdReader

    RrdReader(str(rrd)).store()  # raises on a file without footer
    ents = _entities(rrd)
    assert ents["/joints/left/measured"] == m["ticks"] > 0
    assert ents["/events"] >= 2  # start and the abort


@pytest.mark.parametrize("lockstep", [False])
def test_twin_holds_when_setpoints_stop(raw_client_factory, lockstep):
    from link import protocol as P

    twin = TwinProcess(lockstep=lockstep, extra=["--setpoint-timeout", "0.1"])
    try:
        c = raw_client_factory(twin.endpoint)
        c.declare_executor()
        s0 = c.state("left")
        q = s0.q.copy()
        t = s0.t
        for k in range(1, 151):  # 0.3 s of a slow pan move at 0.5 rad/s
            q[0] += 0.5 * 0.002
            c.servo("left", 11, k, t + k * 0.002, q, np.r_[0.5, np.zeros(5)])
            time.sleep(0.002)
        assert c.wait(lambda: c.states["left"].mode == P.Mode.HOLD, 5.0), c.states["left"]
        s1 = c.state("left")
        assert s1.faults & P.Fault.SETPOINT_TIMEOUT and s1.session == 11
        time.sleep(0.3)  # settle (the last setpoint carried 0.5 rad/s feed-forward)
        s2 = c.state("left")
        time.sleep(0.3)
        s3 = c.state("left")
        assert s3.t > s2.t + 0.1  # still simulating
        assert np.max(np.abs(s3.q - s2.q)) < 2e-3, "moved while holding"
        q_applied = s0.q[0] + 0.5 * 0.002 * s3.applied_seq  # robust to an early hold
        assert s3.applied_seq > 10 and abs(s3.q[0] - q_applied) < 0.01, "did not hold there"
        # the held session never resumes
        c.servo("left", 11, 1000, s2.t, s2.q)
        time.sleep(0.1)
        assert c.state("left").mode == P.Mode.HOLD
        # a new session that loses the executor's liveliness holds as well
        s = c.state("left")
        q, t = s.q.copy(), s.t
        for k in range(1, 50):
            c.servo("left", 12, k, t + k * 0.002, q)
            time.sleep(0.002)
        assert c.wait(lambda: c.states["left"].session == 12 and c.states["left"].mode == 1)
        c.token.undeclare()
        c.token = None
        for k in range(50, 100):
            q[0] += 0.001
            c.servo("left", 12, k, t + k * 0.002, q)
            time.sleep(0.002)
        assert c.wait(lambda: c.states["left"].faults & P.Fault.EXECUTOR_LOST, 5.0)
        s3 = c.state("left")
        assert s3.mode == P.Mode.HOLD and s3.applied_seq < 99
    finally:
        twin.stop()


def test_malformed_messages_are_dropped_and_never_applied(raw_client_factory):
    """Over Zenoh, on the twin process: the owner's first invalid setpoint holds the arm
    (issue 17's rule; every validation rule is tested exactly in tests/link), nothing invalid
    is applied, the arm does not move, the messages are counted. The exact count per rule is
    tests/link/test_arm_core.py's."""
    import struct

    from link import protocol as P

    twin = TwinProcess(lockstep=False, extra=["--setpoint-timeout", "5"])
    try:
        c = raw_client_factory(twin.endpoint)
        c.declare_executor()
        s0 = c.state("left")
        q0, t = s0.q.copy(), s0.t
        c.servo("left", 21, 1, t + 0.002, q0)  # a valid start
        assert c.wait(lambda: c.states["left"].applied_seq == 1 and c.states["left"].session == 21)
        good = P.encode_servo(P.Servo(21, 2, t + 0.004, q0, np.zeros(6)))
        nan = bytearray(good)
        struct.pack_into("<d", nan, 24 + 8, float("nan"))
        q_lim = q0.copy()
        q_lim[2] = 3.5  # beyond the elbow's +-pi
        q_step = q0.copy()
        q_step[0] += 0.1  # 0.1 rad in 2 ms: 25 rad/s
        bad = [
            good[:-4],  # too short: the owner's header, so the owner's violation -> hold
            bytes([9]) + good[1:],
            bytes(nan),
            P.encode_servo(P.Servo(21, 2, t + 0.004, q_lim, np.zeros(6))),
            P.encode_servo(P.Servo(21, 2, t + 0.004, q_step, np.zeros(6))),
        ]
        for buf in bad:
            c.put_servo("left", buf)
        c.session.put("bicell/left/gripper", b'{"v": 1, "id": 1, "cmd": "open", "width": 7}')
        assert c.wait(lambda: c.states["left"].received == 6, 5.0), c.states["left"]
        s = c.state("left")
        assert s.faults & P.Fault.BAD_SIZE, P.describe_faults(s.faults)
        assert s.mode != P.Mode.TRACKING  # held on the owner's violation
        assert s.dropped >= 1 and s.applied_seq == 1, "an invalid setpoint was applied"
        time.sleep(0.2)
        s = c.state("left")
        assert np.max(np.abs(s.q - q0)) < 2e-3 and s.gripper_width > 0.1
        assert c.state("right").dropped == 0
    finally:
        out = twin.stop()
    assert "dropped" in out


def test_sim_writes_a_run_folder(cup_handover_plan_path, tmp_path):
    out = tmp_path / "run"
    plan = str(cup_handover_plan_path)
    cmd = EXEC + ["sim", "cup", "--plan", plan, "--lockstep", "--out", str(out)]
    p = subprocess.run(cmd + ["--quiet"], cwd=REPO, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stdout + p.stderr
    for f in ("plan.json", "plan.npz", "recording.rrd", "metrics.json", "twin.log"):
        assert (out / f).is_file(), f
    m = json.loads((out / "metrics.json").read_text())
    for k in ("final_pos_err_m", "final_angle_err_deg", "dropped", "exec_success"):
        assert k in m
    assert m["exec_success"] is True
    assert read_plan(out / "plan.json").duration == read_plan(plan).duration
    shots = sorted(x.name for x in (out / "snapshots").glob("*.png"))
    assert shots == ["handover.png", "pick.png", "place.png"]
    assert (out / "snapshots" / "pick.png").read_bytes()[:4] == b"\x89PNG"
    assert "twin stopped" in (out / "twin.log").read_text()  # the child was shut down


def test_sim_refuses_a_bad_plan(tmp_path):
    (tmp_path / "plan.json").write_text("{")
    cmd = EXEC + ["sim", "cup", "--plan", str(tmp_path / "plan.json")]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "not valid JSON" in p.stderr and "Traceback" not in p.stderr


def test_lockstep_is_deterministic(cup_plan_path, tmp_path):
    plan = read_plan(cup_plan_path)
    plan.phases = plan.phases[:4]  # to pre-pick, approach, grip, lift
    path = write_plan(plan, tmp_path / "short.json")
    finals = []
    for i in range(2):
        twin = TwinProcess(lockstep=True)
        try:
            summ = tmp_path / f"s{i}.json"
            cmd = EXEC + ["run", str(path), "--connect", twin.endpoint, "--quiet", "--no-rrd"]
            p = subprocess.run(cmd + ["--summary", str(summ)], cwd=REPO, capture_output=True)
            assert p.returncode == 0, p.stderr
        finally:
            twin.stop()
        m = json.loads(summ.read_text())
        finals.append((m["object_final_pos"], m["object_final_quat_wxyz"], m["ticks"]))
    assert finals[0][0][2] > 0.1  # lifted
    assert finals[0][2] == finals[1][2]  # same number of steps
    # the final pose is read from the last objects message received, which may be a step or
    # two older in one run than in the other: equal to well below a millimetre
    np.testing.assert_allclose(finals[0][0], finals[1][0], atol=1e-4)
    np.testing.assert_allclose(np.abs(finals[0][1]), np.abs(finals[1][1]), atol=1e-4)


def test_sim_ctrl_c_stops_the_twin_and_keeps_the_recording(cup_plan_path, tmp_path):
    import signal

    out = tmp_path / "run"
    # realtime on a busy 2-core box: a 50 ms scheduling stall must not end the run before
    # the Ctrl-C it tests (the 50 ms staleness abort has its own test)
    cmd = EXEC + [
        "sim",
        "cup",
        "--plan",
        str(cup_plan_path),
        "--out",
        str(out),
        "--stale-ms",
        "500",
    ]
    # the child starts with Ctrl-C at its default, as from a shell (SIG_IGN left in this
    # process by earlier code would be inherited and mask what the test checks)
    print("SIGINT disposition in the test process:", signal.getsignal(signal.SIGINT))
    ex = subprocess.Popen(
        cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    watchdog = threading.Timer(150, ex.kill)
    watchdog.start()
    try:
        for line in ex.stderr:  # realtime: the first progress line after 2 s of streaming
            if "%]" in line:
                ex.send_signal(signal.SIGINT)
                break
        stdout, stderr = ex.communicate(timeout=60)
    finally:
        watchdog.cancel()
    assert ex.returncode == 130, stdout + stderr
    assert "ABORTED: interrupted" in stdout + stderr
    assert "twin stopped" in (out / "twin.log").read_text()
    from rerun.chunk import RrdReader

    RrdReader(str(out / "recording.rrd")).store()  # complete, with footer
    assert json.loads((out / "metrics.json").read_text())["completed"] is False


def _run_plan(plan, path, endpoint, tmp_path):
    write_plan(plan, path)
    summ = tmp_path / (path.stem + "-summary.json")
    cmd = EXEC + ["run", str(path), "--connect", endpoint, "--quiet", "--no-rrd"]
    p = subprocess.run(cmd + ["--summary", str(summ)], cwd=REPO, capture_output=True, text=True)
    return p, json.loads(summ.read_text())


def test_aborts_on_empty_grip_and_on_tracking_error(cup_plan_path, twin_lockstep, tmp_path):
    from planner.plan import Phase

    plan = read_plan(cup_plan_path)
    plan.phases = [Phase(name="grip air", kind="grip", arms=("left",), stage="pick")]
    p, m = _run_plan(plan, tmp_path / "air.json", twin_lockstep.endpoint, tmp_path)
    assert p.returncode == 1 and "gripper of 'left' closed on nothing" in p.stderr, p.stderr
    # 1.4x the pan velocity limit: every step passes the robot's step check (1.5x), but the
    # servo cannot follow, so the tracking error grows until the executor aborts
    q0 = plan.q_start["left"]
    t = np.arange(251) * 0.002
    v = np.r_[1.4 * 2.094, np.zeros(5)]
    ph = Phase(name="too fast", kind="move", arms=("left",), t=t)
    ph.q["left"] = q0 + t[:, None] * v
    ph.qd["left"] = np.tile(v, (len(t), 1))
    plan.phases = [ph]
    p, m = _run_plan(plan, tmp_path / "fast.json", twin_lockstep.endpoint, tmp_path)
    assert p.returncode == 1 and "tracking error of 'left'" in p.stderr, p.stderr
    assert m["ticks"] < 250 and m["max_track_err_rad"]["left"] > 0.05


def test_frozen_twin_is_stale_state(cup_plan_path, tmp_path):
    import signal

    twin = TwinProcess(lockstep=False)
    summ = tmp_path / "summary.json"
    # a 200 ms limit here: on a busy 2-core box a natural 50 ms stall can come first
    cmd = EXEC + [
        "run",
        str(cup_plan_path),
        "--connect",
        twin.endpoint,
        "--no-rrd",
        "--stale-ms",
        "200",
    ]
    ex = subprocess.Popen(
        cmd + ["--summary", str(summ)], cwd=REPO, stderr=subprocess.PIPE, text=True
    )
    watchdog = threading.Timer(150, ex.kill)
    watchdog.start()
    try:
        for line in ex.stderr:
            if "%]" in line:
                t_stop = time.time()
                twin.proc.send_signal(signal.SIGSTOP)  # alive (TCP open) but silent
                break
        err = ex.stderr.read()
        rc = ex.wait(60)
    finally:
        watchdog.cancel()
        twin.proc.send_signal(signal.SIGCONT)
        twin.stop()
    assert rc == 1 and "ms old (limit 200 ms)" in err, err
    m = json.loads(summ.read_text())
    print(f"stale-state abort {1000 * (m['abort_wall'] - t_stop):.0f} ms after the twin froze")


def _result(**kw):
    from executor.run import Result, Snapshot

    T = {"target": ((0.5, 0.2, 0.1), (1.0, 0.0, 0.0, 0.0))}
    c, s = np.cos(np.radians(45) / 2), np.sin(np.radians(45) / 2)
    place = Snapshot("place", 9.0, {}, {}, ((0.5, 0.212, 0.1), (1.0, 0.0, 0.0, 0.0)))
    base = dict(ok=True, reason="completed", target=T["target"], snapshots=[place])
    base["object_final"] = ((0.5, 0.234, 0.1), (c, s, 0.0, 0.0))  # 34 mm, 45 deg about x
    base.update(kw)
    return Result(**base)


def test_a_failed_execution_always_carries_a_one_line_note():
    from executor.metrics import run_metrics
    from planner.plan import Plan

    plan = Plan("t", "", 0, {}, {}, {}, {}, [])
    m = run_metrics(plan, _result())
    assert not m["exec_success"]
    assert m["exec_note"] == (
        "object 34 mm and 45 deg from its target "
        "(released 12 mm and 0 deg from it, then moved 22 mm and 45 deg)"
    )
    near = _result(object_final=((0.5, 0.21, 0.1), (1.0, 0.0, 0.0, 0.0)))
    m = run_metrics(plan, near)
    assert m["exec_success"] and m["exec_note"] == ""
    dropped = _result(
        ok=False,
        reason="object dropped by 'right' (gripper no longer holds it)",
        abort_phase="left home, right to pre-place",
        object_dropped=True,
    )
    m = run_metrics(plan, dropped)
    assert m["exec_note"] == (
        "object dropped by 'right' (gripper no longer holds it) "
        "(phase 'left home, right to pre-place')"
    )
    m = run_metrics(plan, _result(target=None, snapshots=[]))
    assert m["exec_note"] == "object pose unknown (no world/objects from the robot side)"
    for m in (run_metrics(plan, r) for r in (_result(), dropped)):
        assert "\n" not in m["exec_note"] and m["exec_note"]
