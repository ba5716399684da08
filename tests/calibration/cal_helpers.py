"""Helpers of the calibration tests: the CLI in a subprocess. The twin and the cell configs
come from benchmarks.calib (served_twin: a real `python -m twin serve` process told its
cell config by BICELL_CELL, the override `make sim` honours too)."""

import subprocess
import sys
from pathlib import Path

from benchmarks.calib import LEASE_MS

REPO = Path(__file__).resolve().parents[2]


def run_cli(*args, stdin: str | None = None, timeout: float = 180) -> subprocess.CompletedProcess:
    """`python -m calibration ARGS` in a subprocess (text output captured); commands that
    connect get the served twin's lease (benchmarks.calib.LEASE_MS)."""
    args = [str(a) for a in args]
    if "--connect" in args:
        args += ["--lease-ms", str(LEASE_MS)]
    return subprocess.run(
        [sys.executable, "-m", "calibration", *args],
        cwd=REPO,
        input=stdin,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
