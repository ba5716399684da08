"""`make exec-bench`: realtime execution over Zenoh, on an idle core and with a CPU hog.

The twin server runs as a separate process in real time on loopback (as `make sim` runs it,
recording on); the executor streams at 500 Hz. Measured on the executor's monotonic clock:
- jitter: lateness of each setpoint's send time against the drift-free schedule
  t0 + k * 2 ms (p50, p99, max); a period is missed when its setpoint left more than one
  period late (missed_period_pct);
- state age: per period, the age of the oldest arm's latest state when the executor checked;
- tracking error: per period, the worst |q_measured - q_setpoint| over joints and arms, the
  setpoint being the one the state says was applied (applied_seq);
- latency: from sending setpoint k to receiving the first state whose applied_seq is k.
Parts:
1. a smooth dual-arm swing plan (both arms, 10 s) realtime, and in lockstep for the
   throughput (real-time factor);
2. the built-in tasks' plans (planned once with `make sim`'s settings, cached under
   runs/exec-bench/plans/), each run `--runs` times realtime, then `--runs` times with one
   core kept busy by a bounded CPU loop in another process (the hog), each run with a fresh
   twin; and once in lockstep: the realtime runs' final object position against the
   lockstep run's (final_pos_diff_mm).
Results: results/exec_bench.{json,md} (keys: docs/results.md §5), with the machine's load average.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks import REPO
from executor.run import DT, ExecConfig, Result
from executor.session import execute_plan
from executor.sim import TwinChild
from planner.plan import SAMPLE_DT, Phase, Plan, PlanError, plan_task, read_plan
from twin.cell import ARMS, UR12E_VMAX, load_cell
from twin.files import machine, write_results

PLAN_CACHE = REPO / "runs" / "exec-bench" / "plans"
#: [ms/s] stolen-CPU bins the runs' completions and missed periods are shown by
STOLEN_BINS = (3.5, 7.0, 14.0, 100.0)
HOG_CODE = (
    "import sys, time\n"
    "end = time.monotonic() + float(sys.argv[1])\n"
    "x = 0\n"
    "while time.monotonic() < end:\n"
    "    x += 1\n"
)
BARE_LOOP_CODE = """
import gc, json, sys
import numpy as np
from link.robot_side import Pacer, RtPriority
pr = RtPriority().raise_()
gc.collect(); gc.freeze(); gc.disable()
p = Pacer(0.002, max_late=10**9)
late = np.array([p.wait() for _ in range(int(float(sys.argv[1]) / 0.002))])
print(json.dumps({"late": late.tolist(), "priority": pr.note}))
"""
TWIN_RT = re.compile(
    r"twin realtime: (\d+) periods, (\d+) steps caught up late in (\d+) batches "
    r"\(max (\d+) steps\), (\d+) re-anchors"
)


def bench_plan(seconds: float = 10.0) -> Plan:
    """Both arms swing around home (quintic segments at <= 30 % of the velocity limits)."""
    cell = load_cell()
    home = {a: cell.home(a) for a in ARMS}
    amp = np.array([0.3, 0.2, 0.25, 0.3, 0.3, 0.4])
    phases, n_seg = [], max(2, int(round(seconds / 2.5)))
    q_prev = dict(home)
    for i in range(n_seg):
        sign = 1.0 if i % 2 == 0 else -1.0
        goal = {a: home[a] + (0 if i == n_seg - 1 else sign * amp) for a in ARMS}
        dur = seconds / n_seg
        t = np.arange(int(round(dur / SAMPLE_DT)) + 1) * SAMPLE_DT
        s = t / t[-1]
        s = 10 * s**3 - 15 * s**4 + 6 * s**5
        ph = Phase(name=f"swing {i}", kind="move", arms=ARMS, t=t)
        for a in ARMS:
            ph.q[a] = q_prev[a] + s[:, None] * (goal[a] - q_prev[a])
            ph.qd[a] = np.gradient(ph.q[a], SAMPLE_DT, axis=0)
            assert np.all(np.abs(ph.qd[a]) <= 0.3 * UR12E_VMAX + 1e-9)
        phases.append(ph)
        q_prev = goal
    return Plan(
        task="cup",
        task_hash="",
        seed=0,
        settings={"planner": "exec-bench swing"},
        key_poses={},
        key_configs={},
        q_start=home,
        phases=phases,
    ).finalize()


class Hog:
    """One core kept busy: a bounded busy loop in another process (normal priority)."""

    def __init__(self, seconds: float):
        self.proc = subprocess.Popen([sys.executable, "-c", HOG_CODE, f"{seconds:.1f}"])

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()


def stolen_s(stat: str = "/proc/stat") -> float:
    """[s] CPU time the hypervisor has taken from this machine's virtual CPUs since boot
    (all CPUs: the `steal` column of /proc/stat; 0 where there is none). A 500 Hz loop on a
    virtual CPU that is not running misses its deadlines whatever its priority."""
    try:
        with open(stat) as f:
            cols = f.readline().split()
        return int(cols[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _twin_stats(log: Path) -> dict:
    m = TWIN_RT.search(log.read_text()) if log.exists() else None
    if m is None:
        return {}
    keys = ("periods", "late_steps", "late_batches", "max_batch", "reanchors")
    return dict(zip(keys, map(int, m.groups()), strict=True))


def _run(plan: Plan, lockstep: bool, tmp: Path, task: str = "cup", rrd: bool = False, tag=""):
    """One run with a fresh twin; returns (Result or None, problem, twin stats)."""
    mode = "lockstep" if lockstep else "rt"
    log = tmp / f"twin-{task}-{mode}{tag}.log"
    twin = TwinChild(task, lockstep, "bicell", log)
    try:
        problem = twin.wait_ready()
        if problem:
            return None, problem, {}
        rec = tmp / f"{task}-{mode}{tag}.rrd" if rrd else None
        cfg = ExecConfig(progress_every=0.0)
        res, problem = execute_plan(plan, twin.endpoint, cfg=cfg, rrd=rec)
    finally:
        twin.stop()
    if rec is not None and rec.exists():
        rec.unlink()  # measured with the recording on; the file itself is not kept
    return res, problem, _twin_stats(log)


def _ms(x, q) -> float:
    x = np.asarray(x, float)
    return float(np.percentile(x * 1000.0, q)) if x.size else float("nan")


def builtin_plan(task: str, log=print) -> Plan:
    """The plan `make sim TASK=task` makes (planner defaults, seed 0), cached per task (and
    made again when the task file changed since)."""
    path = PLAN_CACHE / task / "plan.json"
    if path.exists():
        try:
            plan = read_plan(path)
            plan_task(plan)
            return plan
        except PlanError:
            pass
    from planner.api import PlanConfig
    from planner.api import plan as make_plan

    log(f"planning {task} (once; cached in {path.parent}) ...")
    res = make_plan(task, PlanConfig(strategy="handover"))  # the whole sequence
    if not res.ok:
        raise SystemExit(f"error: planning {task} failed: {res.reason}")
    return read_plan(res.write(path))


def _pool(results: list[Result], attr: str) -> np.ndarray:
    parts = [np.asarray(getattr(r, attr), float) for r in results if r is not None]
    return np.concatenate(parts) if parts else np.zeros(0)


def _group(results: list[Result | None]) -> dict:
    """Figures pooled over the periods of a set of realtime runs (aborted ones included:
    their periods were streamed too)."""
    late = _pool(results, "lateness_s")
    age = _pool(results, "state_age_s")
    err = _pool(results, "track_err_rad")
    lat = np.concatenate(
        [np.asarray(v, float) for r in results if r is not None for v in r.latency_s.values()]
        or [np.zeros(0)]
    )
    return {
        "runs": len(results),
        "completed": sum(1 for r in results if r is not None and r.ok),
        "periods": int(late.size),
        "missed_period_pct": float(100.0 * np.mean(late > DT)) if late.size else float("nan"),
        "jitter_p50_ms": _ms(late, 50),
        "jitter_p99_ms": _ms(late, 99),
        "jitter_max_ms": float(late.max() * 1000) if late.size else float("nan"),
        "state_age_p50_ms": _ms(age, 50),
        "state_age_p99_ms": _ms(age, 99),
        "state_age_max_ms": float(age.max() * 1000) if age.size else float("nan"),
        "track_err_p50_mrad": _ms(err, 50),
        "track_err_p99_mrad": _ms(err, 99),
        "track_err_max_mrad": float(err.max() * 1000) if err.size else float("nan"),
        "latency_p50_ms": _ms(lat, 50),
        "latency_p99_ms": _ms(lat, 99),
    }


def _final_pos(res: Result | None):
    if res is None or res.object_final is None:
        return None
    return np.asarray(res.object_final[0], float)


def run_tasks(tasks, runs: int, hog: bool, tmp: Path, log=print) -> tuple[list[dict], dict]:
    """Each task: `runs` realtime runs, `runs` with the hog (hog=True), one lockstep run."""
    rows, pooled = [], {"rt": [], "hog": []}
    for task in tasks:
        plan = builtin_plan(task, log)
        ls, problem, _ = _run(plan, True, tmp, task)
        if ls is None or not ls.ok:
            raise SystemExit(f"error: lockstep run of {task} failed: {problem or ls.reason}")
        p_ls = _final_pos(ls)
        for kind in ("rt", "hog") if hog else ("rt",):
            results, reasons, diffs, twin = [], [], [], []
            stolen = wall = 0.0
            per_run = []  # (missed periods %, stolen ms per s, completed 1/0) of each run
            for i in range(runs):
                h = Hog(plan.duration + 120.0) if kind == "hog" else None
                s0, w0 = stolen_s(), time.monotonic()
                try:
                    res, problem, ts = _run(plan, False, tmp, task, rrd=True, tag=f"-{kind}{i}")
                finally:
                    if h is not None:
                        h.stop()
                stolen, wall = stolen + stolen_s() - s0, wall + time.monotonic() - w0
                ds, dw = stolen_s() - s0, time.monotonic() - w0
                late = np.asarray(res.lateness_s if res is not None else [], float)
                missed = float(100 * np.mean(late > DT)) if late.size else float("nan")
                done = float(res is not None and res.ok)
                per_run.append([missed, 1000 * ds / dw if dw > 0 else float("nan"), done])
                results.append(res)
                twin.append(ts)
                why = problem if res is None else res.reason
                if res is None or not res.ok:
                    reasons.append(why)
                elif p_ls is not None and _final_pos(res) is not None:
                    diffs.append(float(np.linalg.norm(_final_pos(res) - p_ls) * 1000))
                err = max(res.max_track_err_rad.values()) * 1000 if res else float("nan")
                log(
                    f"  {task} {'hog ' if kind == 'hog' else ''}run {i + 1}/{runs}: {why}, "
                    f"max err {err:.1f} mrad, load {os.getloadavg()[0]:.1f}"
                )
            g = _group(results)
            row = {"name": f"{task}_{'hog' if kind == 'hog' else 'realtime'}", "task": task}
            row["hog"] = kind == "hog"
            row.update(g)
            row["failures"] = reasons
            row["final_pos_diff_mm_max"] = max(diffs) if diffs else None
            row["final_pos_diff_mm_p50"] = float(np.median(diffs)) if diffs else None
            row["twin_late_steps"] = sum(t.get("late_steps", 0) for t in twin)
            row["twin_periods"] = sum(t.get("periods", 0) for t in twin)
            row["twin_reanchors"] = sum(t.get("reanchors", 0) for t in twin)
            row["plan_s"] = plan.duration
            #: [ms per s of wall time, all CPUs] taken by the hypervisor during the runs
            row["stolen_ms_per_s"] = 1000 * stolen / wall if wall > 0 else None
            row["stall_graces"] = sum(r.stall_graces for r in results if r is not None)
            row["per_run_missed_pct_stolen_ms_per_s"] = per_run
            rows.append(row)
            pooled[kind] += results
    return rows, pooled


def bare_loop(seconds: float) -> dict:
    """The machine's own floor: a process that only waits for 2 ms deadlines (same Pacer,
    same priority), no Zenoh, no physics. Missed periods here are the scheduler's."""
    import json

    s0, w0 = stolen_s(), time.monotonic()
    out = subprocess.run(
        [sys.executable, "-c", BARE_LOOP_CODE, str(seconds)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=seconds + 120,
        check=True,
    )
    doc = json.loads(out.stdout.strip().splitlines()[-1])
    late = np.asarray(doc["late"])
    return {
        "name": "bare_loop",
        "periods": int(late.size),
        "missed_period_pct": float(100.0 * np.mean(late > DT)),
        "jitter_p50_ms": _ms(late, 50),
        "jitter_p99_ms": _ms(late, 99),
        "jitter_max_ms": float(late.max() * 1000),
        "priority": doc["priority"],
        "stolen_ms_per_s": 1000 * (stolen_s() - s0) / (time.monotonic() - w0),
    }


def _swing(seconds: float, tmp: Path) -> tuple[dict, dict]:
    plan = bench_plan(seconds)
    rt, problem, ts = _run(plan, False, tmp, tag="-swing")
    if rt is None or not rt.ok:
        raise SystemExit(f"error: bench run failed: {problem or rt.reason}")
    ls, problem, _ = _run(plan, True, tmp, tag="-swing")
    if ls is None or not ls.ok:
        raise SystemExit(f"error: bench run failed: {problem or ls.reason}")
    late = np.asarray(rt.lateness_s)
    row_rt = {"name": "swing_realtime", **_group([rt])}
    row_rt["period_jitter_p99_ms"] = _ms(np.abs(np.diff(late)), 99)
    row_rt["max_track_err_rad"] = max(rt.max_track_err_rad.values())
    row_rt["twin_late_steps"] = ts.get("late_steps", 0)
    row_ls = {
        "name": "swing_lockstep",
        "setpoints": ls.ticks,
        "realtime_factor": ls.stream_time_s / ls.wall_time_s,
        "stream_s": ls.stream_time_s,
        "wall_s": ls.wall_time_s,
    }
    return row_rt, row_ls


def _f(x, fmt=".2f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and np.isnan(x)) else format(x, fmt)


def run_bench(
    seconds: float = 10.0,
    out: str | Path = "results/exec_bench",
    runs: int = 20,
    tasks=None,
    hog: bool = True,
    log=print,
) -> dict:
    from twin.task import BUILTIN_TASKS

    tasks = list(tasks or BUILTIN_TASKS)
    load0 = os.getloadavg()
    t0 = time.monotonic()
    bare = bare_loop(seconds)
    with tempfile.TemporaryDirectory() as d:
        row_rt, row_ls = _swing(seconds, Path(d))
        rows, pooled = run_tasks(tasks, runs, hog, Path(d), log) if runs > 0 else ([], {})
    load1 = os.getloadavg()
    g = _group(pooled.get("rt", [])) if runs > 0 else _group([])
    gh = _group(pooled.get("hog", [])) if runs > 0 and hog else None
    diffs = [r["final_pos_diff_mm_max"] for r in rows if r["final_pos_diff_mm_max"] is not None]
    load = f"load avg {load0[0]:.1f} at the start, {load1[0]:.1f} at the end"
    doc = {
        "command": "make exec-bench"
        + (
            ""
            if runs == 20 and hog and len(tasks) == 3
            else f" (python -m benchmarks.exec "
            f"--runs {runs}{'' if hog else ' --no-hog'} --tasks {','.join(tasks)})"
        ),
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "machine": machine(f"shared with other jobs, {load}"),
        "load_avg_start": list(load0),
        "load_avg_end": list(load1),
        "bench_wall_s": time.monotonic() - t0,
        "jitter_p50_ms": g["jitter_p50_ms"] if runs > 0 else row_rt["jitter_p50_ms"],
        "jitter_p99_ms": g["jitter_p99_ms"] if runs > 0 else row_rt["jitter_p99_ms"],
        "latency_ms": g["latency_p50_ms"] if runs > 0 else row_rt["latency_p50_ms"],
        "latency_p99_ms": g["latency_p99_ms"] if runs > 0 else row_rt["latency_p99_ms"],
        "realtime_runs": g["runs"],
        "realtime_completed": g["completed"],
        "missed_period_pct": g["missed_period_pct"],
        "state_age_p99_ms": g["state_age_p99_ms"],
        "track_err_p99_mrad": g["track_err_p99_mrad"],
        "final_pos_diff_mm_max": max(diffs) if diffs else None,
        "bare_loop_missed_period_pct": bare["missed_period_pct"],
        "rows": [row_rt, row_ls, bare, *rows],
    }
    if gh is not None:
        doc.update(
            hog_runs=gh["runs"],
            hog_completed=gh["completed"],
            missed_period_pct_hog=gh["missed_period_pct"],
            state_age_p99_ms_hog=gh["state_age_p99_ms"],
            track_err_p99_mrad_hog=gh["track_err_p99_mrad"],
            jitter_p50_ms_hog=gh["jitter_p50_ms"],
            jitter_p99_ms_hog=gh["jitter_p99_ms"],
            latency_ms_hog=gh["latency_p50_ms"],
        )
    write_results(out, doc, _markdown(doc, seconds, runs, tasks, hog))
    return doc


def _markdown(doc: dict, seconds: float, runs: int, tasks, hog: bool) -> str:
    rows = doc["rows"]
    sw, ls, bare = rows[0], rows[1], rows[2]
    md = [
        "# Execution benchmark",
        "",
        f"`{doc['command']}` on {doc['machine']}, {doc['date']}.",
        "The twin server runs realtime in its own process (SCHED_FIFO where permitted), the "
        "executor streams at 500 Hz over Zenoh (peer, loopback TCP), recording on; each run "
        "with a fresh twin. Goal (issue 16): 20/20 completed per task with and without the "
        "hog, <= 0.1 % missed periods, send jitter p99 <= 1 ms, state age p99 <= 10 ms, "
        "realtime and lockstep final object position within 1 mm.",
        "",
    ]
    if runs > 0:
        md += [
            f"## Built-in plans, {runs} realtime runs per task"
            + (", then as many with a CPU hog" if hog else ""),
            "",
            "| row | completed | missed periods | jitter p50 / p99 / max | state age p99 / max "
            "| tracking err p50 / p99 / max | final pos vs lockstep (max) | twin late steps "
            "| stolen CPU | stall graces |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in rows[3:]:
            md.append(
                f"| {r['name']} | {r['completed']}/{r['runs']} | "
                f"{_f(r['missed_period_pct'], '.3f')} % | {_f(r['jitter_p50_ms'], '.3f')} / "
                f"{_f(r['jitter_p99_ms'], '.3f')} / {_f(r['jitter_max_ms'], '.1f')} ms | "
                f"{_f(r['state_age_p99_ms'])} / {_f(r['state_age_max_ms'], '.1f')} ms | "
                f"{_f(r['track_err_p50_mrad'], '.1f')} / {_f(r['track_err_p99_mrad'], '.1f')} / "
                f"{_f(r['track_err_max_mrad'], '.1f')} mrad | "
                f"{_f(r['final_pos_diff_mm_max'], '.2f')} mm | "
                f"{r['twin_late_steps']} of {r['twin_periods']} | "
                f"{_f(r.get('stolen_ms_per_s'), '.1f')} ms/s | {r.get('stall_graces', 0)} |"
            )
        fails = [(r["name"], f) for r in rows[3:] for f in r["failures"]]
        md += ["", "Pooled over all tasks:", "", "| key | no hog | with hog |", "|---|---|---|"]
        for k in ("missed_period_pct", "state_age_p99_ms", "track_err_p99_mrad", "jitter_p99_ms"):
            md.append(f"| {k} | {_f(doc[k], '.3f')} | {_f(doc.get(k + '_hog'), '.3f')} |")
        md.append(
            f"| completed | {doc['realtime_completed']}/{doc['realtime_runs']} | "
            f"{doc.get('hog_completed', 'n/a')}/{doc.get('hog_runs', 'n/a')} |"
        )
        # per run: missed %, stolen ms/s, completed (1/0; absent in files before 2026-12-20)
        per_run = [x for r in rows[3:] for x in r.get("per_run_missed_pct_stolen_ms_per_s", [])]
        pr = [list(x) + [float("nan")] * (3 - len(x)) for x in per_run]
        pr = np.array([x for x in pr if np.all(np.isfinite(x[:2]))]).reshape(-1, 3)
        if len(pr):
            md += [
                "",
                "Completions and missed periods by the CPU time the hypervisor stole during the "
                "run (`per_run_missed_pct_stolen_ms_per_s` in the JSON rows: missed %, stolen "
                "ms/s, completed):",
                "",
                "| stolen CPU during the run | runs | completed | missed periods (mean) |",
                "|---|---|---|---|",
            ]
            edges = (0.0, *STOLEN_BINS, float("inf"))
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                sel = pr[(pr[:, 1] >= lo) & (pr[:, 1] < hi)]
                span = f">= {lo:.1f} ms/s" if hi == float("inf") else f"{lo:.1f}-{hi:.1f} ms/s"
                mean = _f(float(sel[:, 0].mean()) if len(sel) else None, ".3f")
                done = sel[:, 2][np.isfinite(sel[:, 2])]
                done = f"{int(done.sum())}/{len(done)}" if len(done) else "–"
                md.append(f"| {span} | {len(sel)} | {done} | {mean} % |")
        md += [
            "",
            f"The machine's floor, a process that only waits for 2 ms deadlines ({seconds:.0f} s, "
            f"same Pacer and priority, no Zenoh, no physics): {bare['missed_period_pct']:.3f} % "
            f"missed periods, jitter p99 {bare['jitter_p99_ms']:.3f} ms, max "
            f"{bare['jitter_max_ms']:.1f} ms ({bare['priority']}); the hypervisor took "
            f"{_f(bare.get('stolen_ms_per_s'), '.1f')} ms/s of CPU meanwhile.",
            "",
            "Stolen CPU: time the hypervisor did not run this machine's virtual CPUs (the "
            "`steal` column of /proc/stat, all CPUs, per second of wall time). A loop whose "
            "virtual CPU is not running misses its deadline at any priority; the missed "
            "periods above the floor come in stalls of 2-10 ms, as steal does. Stall graces: "
            "checks after a stall of the executor's own loop that let the receive path deliver "
            "the states queued meanwhile before judging their age (executor.run, "
            "RECEIVE_GRACE_S = 5 ms).",
            "",
        ]
        if fails:
            md += ["Aborted runs:", ""] + [f"- {n}: {f}" for n, f in fails] + [""]
    md += [
        f"## Swing plan ({seconds:.0f} s, both arms)",
        "",
        "| metric | value |",
        "|---|---|",
        f"| send jitter p50 / p99 / max | {sw['jitter_p50_ms']:.3f} / {sw['jitter_p99_ms']:.3f} / "
        f"{sw['jitter_max_ms']:.2f} ms |",
        f"| send interval deviation from 2 ms p99 | {sw['period_jitter_p99_ms']:.3f} ms |",
        f"| setpoint-to-state latency p50 / p99 | {sw['latency_p50_ms']:.2f} / "
        f"{sw['latency_p99_ms']:.2f} ms |",
        f"| state age p99 | {sw['state_age_p99_ms']:.2f} ms |",
        f"| tracking error p50 / p99 / max | {sw['track_err_p50_mrad']:.1f} / "
        f"{sw['track_err_p99_mrad']:.1f} / {sw['track_err_max_mrad']:.1f} mrad |",
        f"| lockstep real-time factor (executor + twin) | {ls['realtime_factor']:.1f}x |",
        "",
        "Latency includes up to one 2 ms twin period (a setpoint waits for the next tick), "
        "one physics step and two Zenoh hops. The machine is shared with other jobs: the "
        "load average is stated above; figures on a busy 2-core machine vary between runs.",
        "",
    ]
    return "\n".join(md)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.exec", description=__doc__.splitlines()[0]
    )
    p.add_argument("--seconds", type=float, default=10.0, help="[s] swing plan duration")
    p.add_argument("--runs", type=int, default=20, help="realtime runs per task (and with hog)")
    p.add_argument("--tasks", default=None, help="comma-separated (default: the built-in ones)")
    p.add_argument("--no-hog", action="store_true", help="skip the runs with a CPU hog")
    p.add_argument("--out", default="results/exec_bench", help="path stem for .json/.md")
    a = p.parse_args(argv)
    if a.runs < 0 or a.seconds <= 0:
        print("error: --runs must be >= 0 and --seconds > 0", file=sys.stderr)
        return 2
    tasks = a.tasks.split(",") if a.tasks else None
    from twin.task import BUILTIN_TASKS

    bad = [t for t in tasks or () if t not in BUILTIN_TASKS]
    if bad:
        print(f"error: --tasks: {', '.join(bad)} not built-in ({', '.join(BUILTIN_TASKS)})",
              file=sys.stderr)  # fmt: skip
        return 2
    doc = run_bench(a.seconds, a.out, a.runs, tasks, not a.no_hog, log=_log)
    print(
        f"realtime {doc['realtime_completed']}/{doc['realtime_runs']} completed, "
        f"hog {doc.get('hog_completed', '-')}/{doc.get('hog_runs', '-')}; jitter p99 "
        f"{doc['jitter_p99_ms']:.3f} ms; state age p99 {_f(doc['state_age_p99_ms'])} ms "
        f"(hog {_f(doc.get('state_age_p99_ms_hog'))}); missed "
        f"{_f(doc['missed_period_pct'], '.3f')} % -> {a.out}.json"
    )
    return 0


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
