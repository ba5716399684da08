"""`make exec-bench`: streaming jitter and setpoint-to-state latency over Zenoh.

The twin server runs as a separate process in real time on loopback; the executor streams a
smooth dual-arm joint plan (both arms, 500 Hz) to it. Measured on the executor's monotonic
clock:
- jitter: lateness of each setpoint's send time against the drift-free schedule
  t0 + k * 2 ms (p50, p99, max); also the deviation of each send interval from 2 ms;
- latency: from sending setpoint k to receiving the first state whose applied_seq is k
  (twin applies it at its next 2 ms tick, steps, publishes);
then the same plan in lockstep for the throughput (real-time factor).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import tempfile
from pathlib import Path

import numpy as np

from executor.run import ExecConfig
from executor.session import execute_plan
from executor.sim import TwinChild
from planner.plan import SAMPLE_DT, Phase, Plan
from twin.cell import ARMS, UR12E_VMAX, load_cell
from twin.files import machine, write_results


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


def _run(plan: Plan, lockstep: bool, tmp: Path):
    twin = TwinChild(
        "cup", lockstep, "bicell", tmp / f"twin-{'lockstep' if lockstep else 'rt'}.log"
    )
    try:
        problem = twin.wait_ready()
        if problem:
            raise SystemExit(f"error: {problem}")
        res, problem = execute_plan(plan, twin.endpoint, cfg=ExecConfig(progress_every=0.0))
    finally:
        twin.stop()
    if res is None or not res.ok:
        raise SystemExit(f"error: bench run failed: {problem or res.reason}")
    return res


def _ms(x, q) -> float:
    return float(np.percentile(np.asarray(x) * 1000.0, q))


def run_bench(seconds: float = 10.0, out: str | Path = "results/exec_bench") -> dict:
    plan = bench_plan(seconds)
    with tempfile.TemporaryDirectory() as d:
        rt = _run(plan, lockstep=False, tmp=Path(d))
        ls = _run(plan, lockstep=True, tmp=Path(d))
    late = np.asarray(rt.lateness_s)
    periods = np.diff(late)  # send interval minus 2 ms
    lat = np.concatenate([np.asarray(v) for v in rt.latency_s.values()])
    row_rt = {
        "name": "realtime_twin",
        "setpoints": int(len(late)),
        "jitter_p50_ms": _ms(late, 50),
        "jitter_p99_ms": _ms(late, 99),
        "jitter_max_ms": float(late.max() * 1000),
        "period_jitter_p50_ms": _ms(np.abs(periods), 50),
        "period_jitter_p99_ms": _ms(np.abs(periods), 99),
        "latency_p50_ms": _ms(lat, 50),
        "latency_p99_ms": _ms(lat, 99),
        "max_track_err_rad": max(rt.max_track_err_rad.values()),
        "stream_s": rt.stream_time_s,
        "wall_s": rt.wall_time_s,
    }
    row_ls = {
        "name": "lockstep_twin",
        "setpoints": ls.ticks,
        "realtime_factor": ls.stream_time_s / ls.wall_time_s,
        "stream_s": ls.stream_time_s,
        "wall_s": ls.wall_time_s,
    }
    doc = {
        "command": "make exec-bench",
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "machine": machine(f"shared with other jobs, load avg {os.getloadavg()[0]:.1f}"),
        "jitter_p50_ms": row_rt["jitter_p50_ms"],
        "jitter_p99_ms": row_rt["jitter_p99_ms"],
        "latency_ms": row_rt["latency_p50_ms"],
        "latency_p99_ms": row_rt["latency_p99_ms"],
        "rows": [row_rt, row_ls],
    }
    md = [
        "# Execution benchmark",
        "",
        f"`{doc['command']}` on {doc['machine']}, {doc['date']}.",
        f"The executor streams a {seconds:.0f} s dual-arm joint plan at 500 Hz over Zenoh "
        "(peer, loopback TCP) to the twin server in its own process.",
        "",
        "| metric | value |",
        "|---|---|",
        f"| send jitter vs drift-free schedule p50 / p99 / max | {row_rt['jitter_p50_ms']:.3f} / "
        f"{row_rt['jitter_p99_ms']:.3f} / {row_rt['jitter_max_ms']:.2f} ms |",
        f"| send interval deviation from 2 ms p50 / p99 | {row_rt['period_jitter_p50_ms']:.3f} / "
        f"{row_rt['period_jitter_p99_ms']:.3f} ms |",
        f"| setpoint-to-state latency p50 / p99 (twin realtime) | {row_rt['latency_p50_ms']:.2f} / "
        f"{row_rt['latency_p99_ms']:.2f} ms |",
        f"| max tracking error | {row_rt['max_track_err_rad'] * 1000:.1f} mrad |",
        f"| lockstep real-time factor (executor + twin) | {row_ls['realtime_factor']:.1f}x |",
        "",
        "Latency includes up to one 2 ms twin period (a setpoint waits for the next tick), "
        "one physics step and two Zenoh hops. Timings on a shared 2-core machine vary "
        "between runs.",
        "",
    ]
    write_results(out, doc, "\n".join(md))
    return doc


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m executor.bench", description=__doc__.splitlines()[0]
    )
    p.add_argument("--seconds", type=float, default=10.0, help="[s] plan duration")
    p.add_argument("--out", default="results/exec_bench", help="path stem for .json/.md")
    a = p.parse_args(argv)
    doc = run_bench(a.seconds, a.out)
    print(
        f"jitter p50 {doc['jitter_p50_ms']:.3f} ms, p99 {doc['jitter_p99_ms']:.3f} ms; "
        f"latency p50 {doc['latency_ms']:.2f} ms, p99 {doc['latency_p99_ms']:.2f} ms; "
        f"lockstep {doc['rows'][1]['realtime_factor']:.1f}x real time -> {a.out}.json"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
