"""`make sim` on a secure cell: the twin child listens with authentication and the cell's
ACL, the executor authenticates as the executor user, the plan runs end to end."""

import json
import subprocess
import sys
from pathlib import Path

from tests.mocks.secure_cell import write_cell_configs

ROOT = Path(__file__).resolve().parents[2]


def test_an_authenticated_executor_runs_make_sim_end_to_end(cup_handover_plan_path, tmp_path):
    cfg = write_cell_configs(tmp_path / "cell")
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "executor", "sim", "cup", "--plan", str(cup_handover_plan_path),
           "--lockstep", "--out", str(out), "--quiet", "--secure", str(cfg.executor),
           "--secure-robot", str(cfg.robot)]  # fmt: skip
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] and m["exec_success"], m["reason"]
    assert "authenticated" in (out / "twin.log").read_text()


def test_a_secure_sim_needs_both_configs(tmp_path):
    cfg = write_cell_configs(tmp_path / "cell")
    cmd = [sys.executable, "-m", "executor", "sim", "cup", "--secure", str(cfg.executor)]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--secure-robot" in p.stderr and "Traceback" not in p.stderr
