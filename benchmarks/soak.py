"""`make soak`: continuous execution of repeated plans against the twin server.

The executor (this process) runs the exec-bench swing plan (both arms, 500 Hz, 4 s of plan)
again and again over Zenoh on loopback: first on a lockstep twin, then (the last
`realtime_fraction` of the time) on a realtime twin. Measured:
- rss_growth_mb: the largest resident-memory growth of the executor (over the whole soak) or
  of a twin server (over its part), from the end of the first run (warm-up: imports, caches,
  Zenoh buffers) to the end; sampled from /proc after every run;
- missed_deadline_pct: realtime runs, the share of setpoints sent later than one 2 ms period
  behind the executor's drift-free schedule;
- runs and completed runs per part; a run that aborts (a stale state on a busy machine, ...)
  is counted with its reason, then a slow joint move brings the arms back to the start.
Bounds it is judged against (stated in results/soak.md): rss growth <= 50 MB, missed
deadlines <= 5 %. `--duration` (and `--plan-seconds`) shorten it: the tests run it for a
few seconds (tests/executor/test_soak.py); `make soak` is the 10-minute run.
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
from benchmarks.exec import bench_plan
from executor.procs import free_port, stop_process
from executor.run import ExecConfig
from executor.session import execute_plan
from link.protocol import PERIOD_S
from planner.plan import SAMPLE_DT, Phase, Plan
from twin.cell import UR12E_VMAX
from twin.files import machine, write_results

RSS_BOUND_MB = 50.0  #: stated bound on memory growth
MISSED_BOUND_PCT = 5.0  #: stated bound on missed realtime deadlines
PLAN_S = 4.0  #: [s] plan length of one run


def rss_mb(pid: int | None = None) -> float:
    """Resident set size [MB] of a process (this one by default), from /proc."""
    path = f"/proc/{pid or 'self'}/status"
    for line in Path(path).read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


class _Twin:
    def __init__(self, lockstep: bool, log: Path):
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        cmd = [sys.executable, "-m", "twin", "serve", "cup", "--listen", self.endpoint]
        cmd += ["--lockstep" if lockstep else "--realtime", "--exit-with-parent"]
        self._log = open(log, "w")  # noqa: SIM115 (closed in stop)
        self.log = log
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=self._log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while "twin serving" not in log.read_text():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise SystemExit(f"error: the twin did not start: {log.read_text()[-300:]}")
            time.sleep(0.05)

    def stop(self) -> None:
        stop_process(self.proc)
        self._log.close()


def _measured_q(endpoint: str) -> dict[str, np.ndarray] | None:
    from executor.link import RobotLink

    link = RobotLink(connect=[endpoint])
    try:
        if link.wait_ready(10.0) is not None:
            return None
        return {a: L.state.q.copy() for a, L in link.arms.items()}
    finally:
        link.close()


def return_plan(q_from: dict, q_to: dict) -> Plan:
    """A slow joint move (<= 20 % of the speed limits, quintic) from q_from to q_to."""
    dist = max(float(np.max(np.abs(q_to[a] - q_from[a]) / UR12E_VMAX)) for a in q_to)
    dur = max(1.0, 1.875 * dist / 0.2)
    t = np.arange(int(round(dur / SAMPLE_DT)) + 1) * SAMPLE_DT
    u = t / t[-1]
    u = 10 * u**3 - 15 * u**4 + 6 * u**5
    ph = Phase(name="back to the start", kind="move", arms=tuple(q_to), t=t)
    for a in q_to:
        ph.q[a] = q_from[a] + u[:, None] * (q_to[a] - q_from[a])
        ph.qd[a] = np.gradient(ph.q[a], SAMPLE_DT, axis=0)
    settings = {"planner": "soak return"}
    return Plan(
        task="cup",
        task_hash="",
        seed=0,
        settings=settings,
        key_poses={},
        key_configs={},
        q_start=dict(q_from),
        phases=[ph],
    ).finalize()


def _recover(plan: Plan, endpoint: str) -> bool:
    """After an aborted run: bring the arms back to the plan's start (up to 3 tries)."""
    for _ in range(3):
        q = _measured_q(endpoint)
        if q is None:
            return False
        if all(np.max(np.abs(q[a] - plan.q_start[a])) < 0.005 for a in q):
            return True
        res, _ = execute_plan(
            return_plan(q, plan.q_start), [endpoint], cfg=ExecConfig(progress_every=0.0)
        )
    q = _measured_q(endpoint)
    return q is not None and all(np.max(np.abs(q[a] - plan.q_start[a])) < 0.005 for a in q)


def _part(name: str, lockstep: bool, seconds: float, plan, tmp: Path, exec_rss: list) -> dict:
    twin = _Twin(lockstep, tmp / f"twin-{name}.log")
    runs = completed = recoveries = 0
    late: list[np.ndarray] = []
    twin_rss: list[float] = []
    t_start = time.monotonic()
    t_end = t_start + seconds
    reasons: dict[str, int] = {}
    try:
        while runs == 0 or time.monotonic() < t_end:
            res, problem = execute_plan(plan, [twin.endpoint], cfg=ExecConfig(progress_every=0.0))
            runs += 1
            if res is not None and res.ok:
                completed += 1
            else:  # counted by kind (numbers stripped); the arms go back to the start
                why = re.sub(r"\d+(\.\d+)?", "#", problem or res.reason)
                reasons[why] = reasons.get(why, 0) + 1
                recoveries += 1
                if not _recover(plan, twin.endpoint):  # counted; tried again after the next
                    key = "the arms could not be brought back to the start (3 tries)"
                    reasons[key] = reasons.get(key, 0) + 1
            if res is not None and not lockstep:
                late.append(np.asarray(res.lateness_s, float))
            exec_rss.append(rss_mb())
            twin_rss.append(rss_mb(twin.proc.pid))
    finally:
        twin.stop()
    lateness = np.concatenate(late) if late else np.zeros(0)
    row = {
        "name": name,
        "runs": runs,
        "completed": completed,
        "recoveries": recoveries,
        "duration_s": round(time.monotonic() - t_start, 1),
        "twin_rss_start_mb": round(twin_rss[0], 1),
        "twin_rss_growth_mb": round(twin_rss[-1] - twin_rss[0], 1),
        "failures": reasons,
    }
    if not lockstep:
        row["setpoints"] = int(lateness.size)
        row["missed_deadline_pct"] = (
            float(100.0 * np.mean(lateness > PERIOD_S)) if lateness.size else 0.0
        )
        row["lateness_p99_ms"] = float(np.percentile(lateness, 99) * 1000) if lateness.size else 0.0
    return row


def run_soak(
    duration_s: float, out, realtime_fraction: float = 0.3, plan_s: float = PLAN_S
) -> dict:
    plan = bench_plan(plan_s)
    t0 = time.monotonic()
    exec_rss: list[float] = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rows = [
            _part("lockstep", True, duration_s * (1 - realtime_fraction), plan, tmp, exec_rss),
            _part("realtime", False, duration_s * realtime_fraction, plan, tmp, exec_rss),
        ]
    growth = max(exec_rss[-1] - exec_rss[0], *(r["twin_rss_growth_mb"] for r in rows))
    rt = rows[1]
    doc = {
        "command": f"make soak SOAK_S={duration_s:g}"
        + (f" (--plan-seconds {plan_s:g})" if plan_s != PLAN_S else ""),
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "machine": machine(f"shared with other jobs, load avg {os.getloadavg()[0]:.1f}"),
        "duration_s": round(time.monotonic() - t0, 1),
        "rss_growth_mb": round(growth, 1),
        "missed_deadline_pct": round(rt["missed_deadline_pct"], 3),
        "executor_rss_start_mb": round(exec_rss[0], 1),
        "executor_rss_growth_mb": round(exec_rss[-1] - exec_rss[0], 1),
        "bounds": {"rss_growth_mb": RSS_BOUND_MB, "missed_deadline_pct": MISSED_BOUND_PCT},
        "within_bounds": bool(
            growth <= RSS_BOUND_MB and rt["missed_deadline_pct"] <= MISSED_BOUND_PCT
        ),
        "rows": rows,
    }
    md = [
        "# Soak",
        "",
        f"`{doc['command']}` on {doc['machine']}, {doc['date']}.",
        f"The executor ran a {plan_s:g} s dual-arm plan again and again for "
        f"{doc['duration_s']:.0f} s over Zenoh (loopback) against the twin server: "
        f"{rows[0]['runs']} runs on a lockstep twin, then {rt['runs']} on a realtime twin.",
        "",
        "| part | time | runs | completed | twin RSS growth | missed deadlines (> 2 ms late) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        missed = f"{r['missed_deadline_pct']:.3f} %" if "missed_deadline_pct" in r else "—"
        md.append(
            f"| {r['name']} | {r['duration_s']:.0f} s | {r['runs']} | {r['completed']} | "
            f"{r['twin_rss_growth_mb']:.1f} MB | {missed} |"
        )
    md += ["", "Runs that did not complete (then the arms were brought back to the start):", ""]
    for r in rows:
        for why, n in sorted(r["failures"].items(), key=lambda x: -x[1]):
            md.append(f"- {r['name']}: {n} x {why}")
        if not r["failures"]:
            md.append(f"- {r['name']}: none")
    md += [
        "",
        f"Executor RSS {doc['executor_rss_start_mb']:.0f} MB after the first run, growth "
        f"{doc['executor_rss_growth_mb']:.1f} MB. Bounds: RSS growth <= {RSS_BOUND_MB:.0f} MB, "
        f"missed deadlines <= {MISSED_BOUND_PCT:.0f} %: "
        f"{'within' if doc['within_bounds'] else 'NOT within'} them. Timings on a shared 2-core "
        "machine vary between runs.",
        "",
    ]
    write_results(out, doc, "\n".join(md))
    return doc


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.soak", description=__doc__.splitlines()[0]
    )
    p.add_argument("--duration", type=float, default=600.0, help="[s] total (default 600)")
    p.add_argument(
        "--realtime-fraction", type=float, default=0.3, help="share on the realtime twin"
    )
    p.add_argument("--plan-seconds", type=float, default=PLAN_S, help="[s] one run's plan")
    p.add_argument("--out", default="results/soak", help="path stem for .json/.md")
    a = p.parse_args(argv)
    if a.duration <= 0 or a.plan_seconds < 2.5 or not 0 < a.realtime_fraction < 1:
        print(
            "error: --duration must be > 0, --plan-seconds >= 2.5 (the swing's speed limit), "
            "--realtime-fraction in (0, 1)",
            file=sys.stderr,
        )
        return 2
    doc = run_soak(a.duration, a.out, a.realtime_fraction, a.plan_seconds)
    print(
        f"soak {doc['duration_s']:.0f} s: rss growth {doc['rss_growth_mb']:.1f} MB, missed "
        f"deadlines {doc['missed_deadline_pct']:.3f} % -> {a.out}.json"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
