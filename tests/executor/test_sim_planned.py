"""The whole system as a user runs it, on a task file outside mjcf/tasks/ (a plain copy of
bridge_brick in a temporary folder; t_brick's seed-0 tuple currently aborts in the twin's
physics at the handover, tracking error 0.051 rad, see the issue notes):
`python -m executor sim <path> --lockstep` plans with the learned models (selection +
motion), starts the twin process, executes over Zenoh on loopback and writes the run folder;
then `python -m executor run` executes the same plan on a twin served from the same file. A
plan whose task file changed since is refused."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.executor.exec_helpers import TwinProcess

ROOT = Path(__file__).resolve().parents[2]


def _run(args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "executor", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("user")
    task = tmp / "tasks" / "my_brick.xml"
    task.parent.mkdir()
    shutil.copy(ROOT / "mjcf" / "tasks" / "bridge_brick.xml", task)
    out = tmp / "run"
    r = _run(["sim", str(task), "--lockstep", "--out", str(out), "--quiet"])
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return task, out


def test_sim_on_a_task_file_outside_the_repo_reaches_the_target(sim_run):
    task, out = sim_run
    m = json.loads((out / "metrics.json").read_text())
    assert m["exec_success"] and not m["dropped"]
    assert m["final_pos_err_m"] < 0.02 and m["final_angle_err_deg"] < 15.0
    for key in ("traj_delta_rad", "traj_len_m", "dur_s", "pk_conf", "pl_conf", "cf"):
        assert key in m, key
    plan = json.loads((out / "plan.json").read_text())
    assert plan["task"] == "my_brick" and plan["task_path"] == str(task.resolve())
    assert (out / "plan.trace.npz").exists()
    assert (out / "recording.rrd").stat().st_size > 0


def test_executor_run_executes_the_plan_on_a_twin_of_the_same_file(sim_run, tmp_path):
    task, out = sim_run
    tp = TwinProcess(task=str(task), lockstep=True)
    try:
        summary = tmp_path / "summary.json"
        r = _run(
            [
                "run",
                str(out / "plan.json"),
                "--connect",
                tp.endpoint,
                "--quiet",
                "--no-rrd",
                "--summary",
                str(summary),
            ]  # fmt: skip
        )
    finally:
        tp.stop()
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    m = json.loads(summary.read_text())
    assert m["completed"] and m["exec_success"], m["reason"]


def test_a_plan_whose_task_file_changed_is_refused_with_one_line(sim_run):
    task, out = sim_run
    original = task.read_text()
    try:
        task.write_text(original.replace("</mujoco>", "<!-- moved the shelf --></mujoco>"))
        r = _run(["run", str(out / "plan.json"), "--connect", "tcp/127.0.0.1:9", "--no-rrd"])
    finally:
        task.write_text(original)
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "changed since the plan was made" in err[0], r.stderr
    assert "Traceback" not in r.stderr
