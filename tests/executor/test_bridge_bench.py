"""make bridge-bench's accounting of servoJ targets against the plan (no processes)."""

import numpy as np

from benchmarks.bridge import _markdown, _summary, walk_plan


def test_walk_counts_superseded_and_off_plan_targets_exactly():
    plan = np.arange(10.0)[:, None] * np.ones((1, 6))  # 10 distinct samples
    sent = plan[[0, 1, 1, 2, 4, 5, 8, 9]]  # a repeat (no new setpoint), skips of 1 and 2
    assert walk_plan(sent, plan) == (3, 0, 9)
    clamped = np.vstack([plan[:3], plan[2] + 0.5, plan[3:]])  # a target between samples
    assert walk_plan(clamped, plan) == (0, 1, 9)
    assert walk_plan(plan[:4], plan)[2] == 3  # the end never reached


def test_summary_and_table_from_rows():
    arm = {
        "servoj_hz": 500.0,
        "period_p50_ms": 2.0,
        "period_p99_ms": 2.5,
        "period_max_ms": 9.0,
        "superseded_pct": 0.2,
        "off_plan": 0,
        "reached_end": True,
        "clamped": 0,
        "overruns": 0,
    }
    rows = [
        {"hog": False, "completed": True, "reason": "completed", "latency_p50_ms": 3.0,
         "stolen_ms_per_s": 20.0, "arms": {"left": arm, "right": dict(arm, superseded_pct=1.0)}},
        {"hog": False, "completed": False, "reason": "state of 'left' is 60 ms old",
         "latency_p50_ms": None, "stolen_ms_per_s": 40.0, "arms": {"left": arm}},
    ]  # fmt: skip
    s = _summary(rows)
    assert (s["runs"], s["completed"], s["superseded_pct_max"]) == (2, 1, 1.0)
    assert s["superseded_pct_median"] == 0.2 and s["stolen_ms_per_s_median"] == 30.0
    doc = {"command": "c", "date": "d", "machine": "m", "rows": rows, "idle": s, "hog": {}}
    md = _markdown(doc)
    assert "| idle | 1 / 2 | 500.0 Hz |" in md and "60 ms old" in md
