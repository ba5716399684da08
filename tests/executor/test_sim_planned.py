"""The whole system as a user runs it: `python -m executor sim cup --lockstep` plans with the
learned models (selection + motion), starts the twin process, executes over Zenoh on
loopback and writes the run folder; the cup ends on its target."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_planned_cup_run_reaches_the_target(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "executor",
            "sim",
            "cup",
            "--lockstep",
            "--out",
            str(out),
            "--quiet",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["exec_success"] and not m["dropped"]
    assert m["final_pos_err_m"] < 0.02 and m["final_angle_err_deg"] < 15.0
    for key in ("traj_delta_rad", "traj_len_m", "dur_s", "pk_conf", "pl_conf", "cf"):
        assert key in m, key
    assert (out / "plan.json").exists() and (out / "plan.trace.npz").exists()
    assert (out / "recording.rrd").stat().st_size > 0
