"""`make sim` on a secure cell: the twin child listens with mutual TLS (the certificates of
`python -m link.secure certs`), authentication and the cell's ACL, the executor connects
over TLS and authenticates as the executor user, the plan runs end to end."""

import json
import stat
import subprocess
import sys
from pathlib import Path

from tests.mocks.secure_cell import write_cell_configs

ROOT = Path(__file__).resolve().parents[2]


def test_an_authenticated_executor_runs_make_sim_end_to_end_over_mutual_tls(
    cup_handover_plan_path, tmp_path
):
    tls = tmp_path / "tls"
    p = subprocess.run([sys.executable, "-m", "link.secure", "certs", str(tls)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert p.returncode == 0, p.stderr
    cfg = write_cell_configs(tmp_path / "cell", tls=tls, mutual=True)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "executor", "sim", "cup", "--plan", str(cup_handover_plan_path),
           "--lockstep", "--out", str(out), "--quiet", "--secure", str(cfg.executor),
           "--secure-robot", str(cfg.robot)]  # fmt: skip
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] and m["exec_success"], m["reason"]
    log = (out / "twin.log").read_text()
    first = log.splitlines()[0]
    assert "authenticated" in first and " on tls/127.0.0.1:" in first, first
    assert "tls (mutual, certificates of the cell's CA), user/password (executor, viewer)" in first
    # the twin's audit: its console (twin.log) and audit.log beside it (0600), which names
    # the executor's certificate and the end of its session
    assert "audit twin: " in log and "cert executor" in log, log[-3000:]
    audit = out / "audit.log"
    assert stat.S_IMODE(audit.stat().st_mode) == 0o600
    text = audit.read_text()
    assert " connected peer=" in text and "cert executor" in text and " end peer=session" in text


def test_a_secure_sim_needs_both_configs(tmp_path):
    cfg = write_cell_configs(tmp_path / "cell")
    cmd = [sys.executable, "-m", "executor", "sim", "cup", "--secure", str(cfg.executor)]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--secure-robot" in p.stderr and "Traceback" not in p.stderr
