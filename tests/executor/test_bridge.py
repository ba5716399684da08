"""The UR bridge end to end: the executor streams the cup plan over Zenoh (loopback, peer
mode, scouting off) to two bridge processes (left, right) running on the ur_rtde fake."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
for p in (HERE.parent / "mocks", HERE, HERE.parent / "twin"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from bridge_harness import (  # noqa: E402
    REPO,
    BridgeProcess,
    expected_commands,
    kill_tree,
    match_plan,
)
from fake_robotiq import FakeRobotiq  # noqa: E402

from planner.plan import read_plan  # noqa: E402

EXEC = [sys.executable, "-m", "executor", "run"]
#: the full-run tests tolerate a descheduled executor on a busy 2-core box; the 20 ms
#: default setpoint timeout is what test_bridge_safety.py checks
LOADED_BOX = ["--setpoint-timeout", "0.1"]


@pytest.fixture(scope="module")
def cup_plan_file(tmp_path_factory):
    """Left picks the cup, carries it 12 cm, places it; right makes a small pan move."""
    from cup_plan import build_cup_plan

    path = tmp_path_factory.mktemp("bridge-plan") / "plan.json"
    build_cup_plan(path)
    return path


def _run_executor(plan_path, bridges, tmp_path, timeout=120, stale_ms=200):
    """stale_ms: the executor's state-age limit, raised from 50 ms for a loaded test box."""
    summ = tmp_path / f"summary-{bridges[0].arm}.json"
    cmd = EXEC + [str(plan_path), "--no-rrd", "--quiet", "--summary", str(summ)]
    cmd += ["--stale-ms", str(stale_ms)]
    for b in bridges:
        cmd += ["--connect", b.endpoint]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout)
    m = json.loads(summ.read_text()) if summ.exists() else {}
    return p, m


def _servoj(log):
    calls = log.of("servoJ")
    return np.array([c.t for c in calls]), np.array([c.args[0] for c in calls], float), calls


def test_cup_plan_on_two_bridges_servoj_at_500hz_matching_the_plan(cup_plan_file, tmp_path):
    plan = read_plan(cup_plan_file)
    grip = FakeRobotiq(object_pos=200)
    left = right = None
    try:
        left = BridgeProcess(
            "left",
            tmp_path,
            fake={"q0": plan.q_start["left"].tolist()},
            extra=["--gripper", "robotiq", "--gripper-port", str(grip.port), *LOADED_BOX],
        )
        right = BridgeProcess(
            "right",
            tmp_path,
            fake={"q0": plan.q_start["right"].tolist()},
            extra=["--gripper", "none", *LOADED_BOX],
        )
        p, m = _run_executor(cup_plan_file, [left, right], tmp_path)
        logs = {"left": left.call_log(), "right": right.call_log()}
    finally:
        kill_tree([b for b in (left, right) if b is not None])
        grip.close()
    assert p.returncode == 0, p.stdout + p.stderr + left.stderr + right.stderr
    assert m["completed"] and m["dropped_messages"] == {"left": 0, "right": 0}, m
    for arm, log in logs.items():
        t, q, calls = _servoj(log)
        # servoJ's six arguments, positionally: q, speed, accel, time 2 ms, lookahead, gain
        assert all(tuple(c.args[3:]) == (0.002, 0.1, 300.0) for c in calls), calls[0].args
        rate = (len(t) - 1) / (t[-1] - t[0])
        idx, skipped = match_plan(q, expected_commands(plan, arm))
        exp = expected_commands(plan, arm)
        assert idx[-1] == len(exp) - 1, "the plan's last sample never reached servoJ"
        print(
            f"{arm}: {len(t)} servoJ over {t[-1] - t[0]:.2f} s = {rate:.1f} Hz; "
            f"{skipped} of {len(exp)} plan samples superseded; "
            f"period p99 {np.percentile(np.diff(t), 99) * 1e3:.2f} ms"
        )
        assert abs(rate - 500.0) <= 25.0, f"{arm}: servoJ at {rate:.1f} Hz"
        assert skipped <= 0.02 * len(exp), f"{arm}: {skipped} plan samples never applied"
        # the END setpoint: servoStop, and no servoJ after it
        stops = log.times("servoStop")
        assert stops and stops[0] > t[-1], f"{arm}: servoJ after servoStop"
        assert log.names()[-1] == "disconnect"
    # the gripper: activated, closed on the cup (HELD), opened to the release width
    sets = grip.lines("SET")
    assert any("ACT 1" in s for s in sets)
    assert any(s.startswith("SET POS 255") for s in sets), sets
    assert any(s.startswith(f"SET POS {round(255 * (1 - 0.12 / 0.14))} ") for s in sets), sets
