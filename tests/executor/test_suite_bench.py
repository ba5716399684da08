"""The suite sweep: results file, resume, a kill mid-sweep, crashing runs, Ray = local pool."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmarks.suite import Journal, run_key, suite_tasks, sweep, wilson
from tests.executor.bench_helpers import crashing_run, synthetic_run
from twin.task import SUITE_DIR

ROOT = Path(__file__).resolve().parents[2]
TASKS = [SUITE_DIR / "suite_easy_00.xml", SUITE_DIR / "suite_easy_01.xml"]
CONFIGS = ["noebm", "nomcmc"]  # cheap: the sweep machinery is under test
ARGS = ["--tasks", *map(str, TASKS), "--configs", *CONFIGS, "--pairs", "16", "--no-progress"]


def test_wilson_interval():
    lo, hi = wilson(5, 10)
    assert math.isclose(lo, 23.659, abs_tol=0.01) and math.isclose(hi, 76.341, abs_tol=0.01)
    assert wilson(0, 10)[0] == 0.0 and math.isclose(wilson(10, 10)[1], 100.0)


def test_quick_takes_four_tasks_per_tier():
    tasks = suite_tasks(SUITE_DIR, quick=True)
    assert len(tasks) == 12 and tasks[0].name == "suite_easy_00.xml"


@pytest.fixture(scope="module")
def killed_then_resumed(tmp_path_factory):
    """python -m benchmarks.suite on 2 tasks x 2 configurations, killed after its first
    finished run, then run again to the end, then once more."""
    out = tmp_path_factory.mktemp("bench") / "bench"
    jsonl = out.with_name("bench.runs.jsonl")
    cmd = [sys.executable, "-m", "benchmarks.suite", *ARGS, "--out", str(out)]
    p = subprocess.Popen(cmd + ["--workers", "1"], cwd=ROOT, start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and p.poll() is None:
        if jsonl.exists() and jsonl.read_text().count("\n") >= 1:
            break
        time.sleep(0.2)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    before = jsonl.read_text().splitlines()
    assert before, "no run finished before the kill"
    r2 = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r2.returncode == 0, r2.stderr[-2000:]
    r3 = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r3.returncode == 0, r3.stderr[-2000:]
    return out, before, r2.stdout, r3.stdout


def test_a_killed_sweep_loses_no_finished_run_and_resumes(killed_then_resumed):
    out, before, second, third = killed_then_resumed
    lines = out.with_name("bench.runs.jsonl").read_text().splitlines()
    assert lines[: len(before)] == before  # finished runs kept as they were
    keys = [run_key(r["task_path"], r["config"], r["seed"]) for r in map(json.loads, lines)]
    assert len(keys) == len(set(keys)) == 4  # every run once: nothing redone
    assert f"{len(before)} done before, {4 - len(before)} to run" in second
    assert "4 done before, 0 to run" in third


def test_the_results_file_is_well_formed(killed_then_resumed):
    out = killed_then_resumed[0]
    doc = json.loads(out.with_suffix(".json").read_text())
    assert {"command", "date", "machine", "rows", "runs"} <= set(doc)
    assert [(r["name"], r.get("tier", "all")) for r in doc["rows"]] == [
        ("noebm", "all"), ("nomcmc", "all"), ("noebm", "easy"), ("nomcmc", "easy")
    ]  # fmt: skip
    for row in doc["rows"]:
        for k in ("traj_delta_rad", "succ_pct", "exec_pct", "cf", "plan_time_s",
                  "feasible_pct", "traj_bound_ratio"):  # fmt: skip
            assert k in row, k
        lo, hi = row["succ_ci95"]
        assert 0 <= lo <= row["succ_pct"] <= hi + 1e-9 <= 100 + 1e-9
    for r in doc["runs"]:
        assert r["tier"] == "easy" and r["config"] in CONFIGS and not r["failed"], r["note"]
        assert r["planned"] or r["note"]
    md = out.with_suffix(".md").read_text()
    assert "| nomcmc | easy | 2 |" in md


def test_crashing_runs_are_recorded_and_the_sweep_goes_on(tmp_path):
    tasks = [tmp_path / "a.xml", tmp_path / "b.xml"]
    doc = sweep(tasks, ["full", "ho", "noebm"], [0], tmp_path / "bench", workers=2,
                fn=crashing_run, progress=False)  # fmt: skip
    runs = {(Path(r["task_path"]).stem, r["config"]): r for r in doc["runs"]}
    assert len(runs) == 6
    for t in ("a", "b"):
        assert runs[(t, "ho")]["failed"] and "worker process died" in runs[(t, "ho")]["note"]
        assert not runs[(t, "full")]["failed"] and not runs[(t, "noebm")]["failed"]
    assert len(Journal(tmp_path / "bench.runs.jsonl").load()) == 6


def test_an_exception_in_a_real_run_is_a_failed_run(tmp_path):
    doc = sweep([tmp_path / "missing.xml"], ["full"], [0], tmp_path / "bench", workers=1,
                progress=False)  # fmt: skip
    (r,) = doc["runs"]
    assert r["failed"] and r["note"].startswith("crash: TaskError")


def test_ray_gives_the_same_runs_as_the_local_pool(killed_then_resumed, tmp_path):
    pytest.importorskip("ray")
    import ray

    local = {
        run_key(r["task_path"], r["config"], r["seed"]): r
        for r in json.loads(killed_then_resumed[0].with_suffix(".json").read_text())["runs"]
    }
    try:
        doc = sweep(TASKS, CONFIGS, [0], tmp_path / "bench", pairs=16, progress=False,
                    ray_init={"num_cpus": 2, "include_dashboard": False,
                              "log_to_driver": False})  # fmt: skip
    finally:
        ray.shutdown()
    assert len(doc["runs"]) == 4
    for r in doc["runs"]:
        ref = local[run_key(r["task_path"], r["config"], r["seed"])]
        for k in ("cf", "feasible", "planned", "pk_conf", "pl_conf", "rg_cost"):
            a, b = r[k], ref[k]
            assert a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b)), k


def test_synthetic_rows_aggregate(tmp_path):
    doc = sweep([tmp_path / "t.xml"], ["full"], [0, 1], tmp_path / "b", workers=1,
                fn=synthetic_run, progress=False)  # fmt: skip
    row = doc["rows"][0]
    assert row["succ_pct"] == 100.0 and row["traj_bound_ratio"] == 1.25
    assert row["feasible_pct"] == 100.0 and math.isclose(row["succ_ci95"][1], 100.0)


def test_k_ablation_plot_from_synthetic_runs(tmp_path):
    from benchmarks.ablation import plot

    doc = sweep([tmp_path / "t.xml"], ["full:k=1", "full:k=3"], [0], tmp_path / "k", workers=1,
                fn=synthetic_run, progress=False)  # fmt: skip
    png = plot(doc)
    assert png[:4] == b"\x89PNG" and len(png) > 10_000


def test_config_overrides_are_parsed_and_bad_ones_refused():
    from benchmarks.paper import parse_config

    c = parse_config("full:k=5,mcmc=2")
    assert (c.mode, c.k, c.mcmc) == ("full", 5, 2)
    with pytest.raises(ValueError, match="unknown setting 'speed'"):
        parse_config("full:speed=2")
    with pytest.raises(ValueError, match="mode must be one of"):
        parse_config("fastest")
    c = parse_config("sim:perception=cameras")
    assert (c.mode, c.perception, c.strategy, c.rehearse) == ("scene", "cameras", "auto", 3)
    with pytest.raises(ValueError, match="perception must be one of"):
        parse_config("sim:perception=lidar")
    # the profile is always named: a sweep's Planner keeps the motion it was last given
    assert parse_config("sim:profile=fast").motion.profile == "fast"
    assert parse_config("sim").motion.profile == "default"
    assert parse_config("full").motion.profile == "default"
    with pytest.raises(ValueError, match="profile must be one of"):
        parse_config("sim:profile=faster")
    assert parse_config("sim:half_turn=0").sampler.scene.half_turn is False
    assert parse_config("sim").sampler is None


def test_paired_compares_only_the_runs_both_configurations_planned():
    from benchmarks.suite import markdown, paired

    def run(c, t, d, planned=True):
        return {"config": c, "task_path": t, "seed": 0, "planned": planned,
                "traj_delta_rad": d, "dur_s": 1.0}  # fmt: skip

    runs = [run("scene", "a", 4.0), run("scene", "b", 6.0), run("scene", "c", 9.0),
            run("noebm", "a", 8.0), run("noebm", "b", 10.0, planned=False),
            run("full", "z", 5.0)]  # fmt: skip
    pr = paired(runs, ["scene", "noebm", "full"])
    assert pr[0]["runs"] == 1 and pr[0]["traj_delta_rad"] == [4.0, 8.0, -50.0]
    assert pr[1]["runs"] == 0 and math.isnan(pr[1]["traj_delta_rad"][0])
    doc = {"command": "x", "date": "d", "machine": "m", "wall_s": 1.0, "new_runs": 0,
           "workers": "w", "tasks": ["a"], "suite": "s", "seeds": [0], "configs": ["scene"],
           "rows": [], "paired": pr, "runs": []}  # fmt: skip
    md = markdown(doc)
    assert "| noebm | 1 | 4.00 / 8.00 (-50 %)" in md and "| full | 0 | – |" in md


def test_workers_exit_when_the_sweep_is_killed(tmp_path):
    """SIGKILL of the sweep process alone (not its group): its worker processes exit too."""
    out = tmp_path / "bench"
    cmd = [sys.executable, "-m", "benchmarks.suite", *ARGS, "--out", str(out)]
    p = subprocess.Popen(cmd + ["--workers", "1"], cwd=ROOT, start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    children_file = Path(f"/proc/{p.pid}/task/{p.pid}/children")
    kids: list[int] = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not kids:
        kids = [int(x) for x in children_file.read_text().split()]
        time.sleep(0.2)
    assert kids, "the sweep started no worker"
    time.sleep(2.0)  # the worker is up (its initializer has run)
    p.kill()
    p.wait()
    deadline = time.monotonic() + 15
    alive = kids
    while time.monotonic() < deadline and alive:
        alive = [k for k in kids if Path(f"/proc/{k}").exists()
                 and "Z" not in Path(f"/proc/{k}/stat").read_text().split()[2]]  # fmt: skip
        time.sleep(0.2)
    for k in alive:  # leave nothing behind either way
        os.kill(k, signal.SIGKILL)
    assert not alive, f"workers {alive} outlived the sweep"


def test_each_run_gets_a_fresh_worker_process():
    """OMPL's random sequence is per process: a worker reused across runs would plan a run
    differently depending on the runs before it. Three runs on one worker: three processes."""
    from benchmarks.suite import _pool

    pool = _pool(1)
    try:
        pids = [pool.submit(os.getpid).result(timeout=120) for _ in range(3)]
    finally:
        pool.shutdown()
    assert len(set(pids)) == 3 and os.getpid() not in pids, pids
