"""Run functions injected into benchmarks.suite.sweep by the tests (importable by the
spawned worker processes): a cheap synthetic run, and one that kills its worker process."""

import os
from pathlib import Path

from benchmarks.suite import failed_run


def synthetic_run(task: str, config: str, seed: int, pairs=None) -> dict:
    row = failed_run(task, config, seed, "", tier="easy")
    row.update(failed=False, feasible=True, planned=True, succ_pct=100.0, exec_pct=100.0, cf=3)
    row.update(traj_delta_rad=2.0, traj_bound_rad=1.6, traj_bound_ratio=1.25, plan_time_s=0.1)
    return row


def crashing_run(task: str, config: str, seed: int, pairs=None) -> dict:
    """Kills its own worker process for config 'ho' (a segfault stand-in)."""
    if config == "ho":
        os._exit(3)
    return synthetic_run(task, config, seed, pairs)


def task_stem(path: str) -> str:
    return Path(path).stem
