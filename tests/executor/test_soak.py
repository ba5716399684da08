"""The soak benchmark, shortened: both parts run, results/soak-style files with docs/results.md
keys are written (the 10-minute figures come from `make soak`)."""

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent.parent


def test_a_short_soak_writes_its_results(tmp_path):
    out = tmp_path / "soak"
    cmd = [sys.executable, "-m", "benchmarks.soak", "--duration", "2", "--plan-seconds", "2.5"]
    p = subprocess.run(
        cmd + ["--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=240
    )
    assert p.returncode == 0, p.stdout + p.stderr
    d = json.loads(out.with_suffix(".json").read_text())
    for k in ("command", "date", "machine", "duration_s", "rss_growth_mb", "missed_deadline_pct"):
        assert k in d, k
    rows = {r["name"]: r for r in d["rows"]}
    assert set(rows) == {"lockstep", "realtime"}
    lock, rt = rows["lockstep"], rows["realtime"]
    assert lock["runs"] >= 1 and lock["completed"] == lock["runs"], lock
    # realtime on a loaded 2-core box may abort on a stale state: counted, with its reason
    assert rt["runs"] >= 1 and rt["setpoints"] >= 100, rt
    assert rt["completed"] + sum(rt["failures"].values()) == rt["runs"], rt
    assert 0.0 <= d["missed_deadline_pct"] <= 100.0 and d["rss_growth_mb"] == d["rss_growth_mb"]
    assert "| realtime |" in out.with_suffix(".md").read_text()


def test_bad_soak_arguments_are_one_line():
    cmd = [sys.executable, "-m", "benchmarks.soak", "--duration", "0"]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
