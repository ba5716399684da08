"""`make bridge-bench`: the UR bridge's 500 Hz loop under the executor, on the ur_rtde fake.

The executor streams the plan `make sim TASK=cup` makes (cached as exec-bench caches it) over
Zenoh on loopback to two bridge processes (left, right). The robots are not here: each bridge
runs on the ur_rtde fake and a Robotiq fake from tests/mocks, which log every call with its
time. The limits are the real ones: the bridge's 20 ms setpoint timeout and the executor's
50 ms state age; only the tracking limit is raised to 0.3 rad, because the fake arm's
first-order response is not a UR12e servo (the twin's tracking is exec-bench's). Per run and
arm, from the fake's call log:
- servoJ rate [Hz] and the loop's period p50 / p99 / max [ms];
- superseded: distinct plan samples never sent to servoJ (a backlog after a stall,
  drained), in % of the arm's distinct plan samples; off_plan: servoJ targets that are not
  a plan sample (0 unless the speed clamp cut one); clamped and overruns (the bridge's exit
  line);
- the run: completed or the executor's reason, its latency p50 (setpoint sent -> state that
  applied it), the CPU time the hypervisor stole during it [ms/s].
Runs: --runs on an otherwise idle machine, then --runs with one core kept busy by
exec-bench's hog. Results: results/bridge_bench.{json,md}.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks import REPO
from benchmarks.exec import PLAN_CACHE, Hog, builtin_plan, stolen_s
from tests.mocks.bridge_harness import (
    EXEC,
    BridgeProcess,
    expected_commands,
    kill_tree,
    plan_indices,
)
from tests.mocks.fake_robotiq import FakeRobotiq
from twin.cell import ARMS
from twin.files import machine, write_results

STOPPED = re.compile(r"bridge (\w+) stopped: .*clamped (\d+), overruns (\d+)")
TRACK_ERR = 0.3  #: [rad] the fake arm lags more than a UR12e servo (see the docstring)


def walk_plan(servo_q: np.ndarray, expected: np.ndarray, tol: float = 1e-9, window: int = 600):
    """(plan samples superseded, servoJ targets off the plan, last plan index reached)."""
    idx, skipped = plan_indices(servo_q, expected, tol, window)
    on = idx[idx >= 0]
    return skipped, int((idx < 0).sum()), int(on[-1]) if on.size else 0


def one_run(plan_path: Path, plan, tmp: Path, hog: bool) -> dict:
    grips = {a: FakeRobotiq(object_pos=200) for a in ARMS}
    bridges: dict = {}
    h = Hog(300.0) if hog else None
    stolen0, t0 = stolen_s(), time.monotonic()
    summ = tmp / f"summary-{time.monotonic_ns()}.json"
    try:
        for a in ARMS:
            bridges[a] = BridgeProcess(
                a,
                tmp,
                fake={"q0": plan.q_start[a].tolist()},
                extra=["--gripper", "robotiq", "--gripper-port", str(grips[a].port)],
            )
        cmd = [*EXEC, str(plan_path), "--no-rrd", "--quiet", "--summary", str(summ)]
        cmd += ["--track-err", str(TRACK_ERR)]
        for b in bridges.values():
            cmd += ["--connect", b.endpoint]
        p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
        logs = {a: b.call_log() for a, b in bridges.items()}
    finally:
        kill_tree(list(bridges.values()))
        for g in grips.values():
            g.close()
        if h is not None:
            h.stop()
    wall = time.monotonic() - t0
    m = json.loads(summ.read_text()) if summ.exists() else {}
    err = "".join(b.stderr for b in bridges.values())
    exit_line = {g[0]: (int(g[1]), int(g[2])) for g in STOPPED.findall(err)}
    row = {
        "hog": hog,
        "completed": bool(m.get("completed")) and p.returncode == 0,
        "reason": m.get("reason") or (p.stderr.strip().splitlines() or ["?"])[-1],
        "latency_p50_ms": m.get("latency_p50_ms"),
        "stolen_ms_per_s": 1000.0 * (stolen_s() - stolen0) / wall,
        "arms": {},
    }
    for a, log in logs.items():
        calls = log.of("servoJ")
        t = np.array([c.t for c in calls])
        q = np.array([c.args[0] for c in calls], float)
        exp = expected_commands(plan, a)
        skipped, off, last = walk_plan(q, exp) if len(q) else (len(exp), 0, 0)
        d = np.diff(t) * 1e3 if len(t) > 1 else np.zeros(1)
        clamped, overruns = exit_line.get(a, (-1, -1))
        row["arms"][a] = {
            "servoj_hz": (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 else 0.0,
            "period_p50_ms": float(np.percentile(d, 50)),
            "period_p99_ms": float(np.percentile(d, 99)),
            "period_max_ms": float(d.max()),
            "superseded_pct": 100.0 * skipped / len(exp),
            "off_plan": off,
            "reached_end": last == len(exp) - 1,
            "clamped": clamped,
            "overruns": overruns,
        }
    return row


def _summary(rows: list[dict]) -> dict:
    if not rows:
        return {}
    arms = [r["arms"][a] for r in rows for a in r["arms"]]

    def med(k):
        return float(np.median([x[k] for x in arms])) if arms else float("nan")

    lat = [r["latency_p50_ms"] for r in rows if r["latency_p50_ms"] is not None]
    return {
        "runs": len(rows),
        "completed": sum(r["completed"] for r in rows),
        "servoj_hz_median": med("servoj_hz"),
        "period_p99_ms_median": med("period_p99_ms"),
        "period_max_ms_max": max(x["period_max_ms"] for x in arms) if arms else float("nan"),
        "superseded_pct_median": med("superseded_pct"),
        "superseded_pct_max": max(x["superseded_pct"] for x in arms) if arms else float("nan"),
        "off_plan_total": sum(x["off_plan"] for x in arms),
        "clamped_total": sum(max(0, x["clamped"]) for x in arms),
        "latency_p50_ms_median": float(np.median(lat)) if lat else float("nan"),
        "stolen_ms_per_s_median": float(np.median([r["stolen_ms_per_s"] for r in rows])),
    }


def _markdown(doc: dict) -> str:
    out = [
        "# Bridge benchmark: the UR bridge's 500 Hz loop under the executor",
        "",
        f"`make bridge-bench` ({doc['command']}), {doc['date']}, {doc['machine']}.",
        "",
        "The cup plan of `make sim TASK=cup` streamed to two bridges (left, right) on the "
        "ur_rtde and Robotiq fakes of tests/mocks (no robot here), real limits: 20 ms setpoint "
        "timeout, 50 ms state age (tracking limit 0.3 rad: the fake arm is no UR servo). "
        "Figures per arm and run, medians over both arms of all runs.",
        "",
        "| condition | completed | servoJ rate | period p99 | period max | superseded "
        "(median / max) | off-plan targets | clamped | latency p50 | CPU stolen |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in (("idle", doc.get("idle")), ("one core busy (hog)", doc.get("hog"))):
        if not s:
            continue
        out.append(
            f"| {name} | {s['completed']} / {s['runs']} | {s['servoj_hz_median']:.1f} Hz | "
            f"{s['period_p99_ms_median']:.2f} ms | {s['period_max_ms_max']:.1f} ms | "
            f"{s['superseded_pct_median']:.1f} % / {s['superseded_pct_max']:.1f} % | "
            f"{s['off_plan_total']} | {s['clamped_total']} | "
            f"{s['latency_p50_ms_median']:.1f} ms | {s['stolen_ms_per_s_median']:.0f} ms/s |"
        )
    fails = [r for r in doc["rows"] if not r["completed"]]
    if fails:
        out += ["", "Runs that did not complete:", ""]
        out += [f"- {'hog' if r['hog'] else 'idle'}: {r['reason']}" for r in fails]
    out += [
        "",
        "superseded: distinct plan samples the bridge never sent to servoJ because it "
        "drained a backlog after a stall (link.arm_core.ArmCore.take_realtime: only a "
        "standing backlog, within the joint speed limit); off-plan targets: servoJ targets "
        "that are no plan sample (the speed clamp cut a jump). CPU stolen: the hypervisor's "
        "steal time on all CPUs "
        "during the run, per second of it.",
        "",
    ]
    return "\n".join(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.bridge", description=__doc__.splitlines()[0]
    )
    p.add_argument("--runs", type=int, default=5, help="runs per condition (idle, hog)")
    p.add_argument("--no-hog", action="store_true", help="skip the runs with a CPU hog")
    p.add_argument("--out", default="results/bridge_bench", help="path stem for .json/.md")
    a = p.parse_args(argv)
    if a.runs < 1:
        print("error: --runs must be >= 1", file=sys.stderr)
        return 2
    plan = builtin_plan("cup", log=_log)
    plan_path = PLAN_CACHE / "cup" / "plan.json"  # where builtin_plan keeps it
    doc = {
        "command": " ".join(["python -m benchmarks.bridge", *(argv or sys.argv[1:])]),
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine(),
        "rows": [],
    }
    with tempfile.TemporaryDirectory(prefix="bridge-bench-") as tmp:
        for hog in (False,) if a.no_hog else (False, True):
            for i in range(a.runs):
                row = one_run(plan_path, plan, Path(tmp), hog)
                doc["rows"].append(row)
                ar = row["arms"]
                _log(
                    f"{'hog ' if hog else 'idle'} run {i + 1}/{a.runs}: "
                    f"{'completed' if row['completed'] else row['reason']}; servoJ "
                    + ", ".join(
                        f"{k} {v['servoj_hz']:.0f} Hz p99 {v['period_p99_ms']:.1f} ms "
                        f"superseded {v['superseded_pct']:.1f} %"
                        for k, v in ar.items()
                    )
                )
    doc["idle"] = _summary([r for r in doc["rows"] if not r["hog"]])
    doc["hog"] = _summary([r for r in doc["rows"] if r["hog"]])
    write_results(a.out, doc, _markdown(doc))
    s = doc["idle"]
    print(
        f"idle {s['completed']}/{s['runs']} completed, servoJ {s['servoj_hz_median']:.1f} Hz, "
        f"superseded {s['superseded_pct_median']:.1f} % -> {a.out}.json"
    )
    return 0


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
