"""The UR bridge end to end: the executor streams the cup plan over Zenoh (loopback, peer
mode, scouting off) to two bridge processes (left, right) running on the ur_rtde fake."""

from pathlib import Path

import numpy as np

from executor.bridges.server import MAX_LATE
from planner.plan import read_plan
from tests.mocks.bridge_harness import (
    LOADED_BOX,
    BridgeProcess,
    expected_commands,
    kill_tree,
    match_plan,
    run_executor,
)
from tests.mocks.fake_robotiq import FakeRobotiq

HERE = Path(__file__).resolve().parent


def _stopped(err: str, arm: str) -> str:
    """The bridge's last line: its counters (received, applied, clamped, overruns, holds)."""
    return next(ln for ln in err.splitlines() if ln.startswith(f"bridge {arm} stopped:"))


def _servoj(log):
    calls = log.of("servoJ")
    return np.array([c.t for c in calls]), np.array([c.args[0] for c in calls], float), calls


def test_cup_handover_on_two_bridges_servoj_at_500hz_matching_the_plan(
    cup_handover_plan_path,  # conftest.py
    tmp_path,
):
    """grasp -> handover -> regrasp -> place streamed to two bridges (robotiq on both)."""
    plan = read_plan(cup_handover_plan_path)
    grips = {a: FakeRobotiq(object_pos=200) for a in ("left", "right")}
    bridges = {}
    try:
        for a in ("left", "right"):
            port = str(grips[a].port)
            bridges[a] = BridgeProcess(
                a,
                tmp_path,
                fake={"q0": plan.q_start[a].tolist()},
                extra=["--gripper", "robotiq", "--gripper-port", port, *LOADED_BOX],
            )
        p, m = run_executor(cup_handover_plan_path, list(bridges.values()), tmp_path)
        logs = {a: b.call_log() for a, b in bridges.items()}
    finally:
        kill_tree(list(bridges.values()))
        for g in grips.values():
            g.close()
    err = "".join(b.stderr for b in bridges.values())
    assert p.returncode == 0, p.stdout + p.stderr + err
    assert m["completed"] and m["dropped_messages"] == {"left": 0, "right": 0}, m
    for arm, log in logs.items():
        t, q, calls = _servoj(log)
        # servoJ's six arguments, positionally: q, speed, accel, time 2 ms, lookahead, gain
        assert all(tuple(c.args[3:]) == (0.002, 0.1, 300.0) for c in calls), calls[0].args
        rate = (len(t) - 1) / (t[-1] - t[0])
        exp = expected_commands(plan, arm)
        # exact on any host: every servoJ target is a plan sample, in order. A backlog after a
        # stall (this shared box stalls processes for 10-200 ms) is applied in order or drained
        # by skipping samples within the speed limit, never by a jump the clamp has to cut
        idx, skipped = match_plan(q, exp, max_skip=300)
        assert idx[-1] == len(exp) - 1, "the plan's last sample never reached servoJ"
        assert "clamped 0," in _stopped(err, arm), _stopped(err, arm)
        # a drift-free 500 Hz schedule: a late period is caught up (at most MAX_LATE behind,
        # else re-anchored), none is ever added
        span = t[-1] - t[0] + MAX_LATE
        assert len(t) - 1 <= span / 0.002 + 1, f"{arm}: servoJ faster than 500 Hz"
        # the rate and the samples superseded depend on the host's stalls: figures, not limits
        print(
            f"{arm}: {len(t)} servoJ over {t[-1] - t[0]:.2f} s = {rate:.1f} Hz; "
            f"{skipped} of {len(exp)} plan samples superseded; "
            f"period p99 {np.percentile(np.diff(t), 99) * 1e3:.2f} ms"
        )
        # the END setpoint: servoStop, and no servoJ after it
        stops = log.times("servoStop")
        assert stops and stops[0] > t[-1], f"{arm}: servoJ after servoStop"
        assert log.names()[-1] == "disconnect"
        assert "holds: end of session" in bridges[arm].stderr, bridges[arm].stderr
    # each gripper: activated, closed on the cup (HELD), opened to the release width
    for a, g in grips.items():
        sets = g.lines("SET")
        assert any("ACT 1" in s for s in sets), (a, sets)
        assert any(s.startswith("SET POS 255") for s in sets), (a, sets)
        assert any(s.startswith(f"SET POS {round(255 * (1 - 0.12 / 0.14))} ") for s in sets)
