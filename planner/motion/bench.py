"""Motion benchmark: `make motion-bench` -> results/motion_bench.json / .md.

Per built-in task: select a tuple (full mode, seed 0), then time motion generation (key
configurations, paths, timing, per-sample checks) over repeats; verify every plan.
"""

from __future__ import annotations

import argparse
import json
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

from planner.motion import KeyPoses, MotionError, SequencePlanner, build_plan
from planner.motion.verify import verify_plan
from planner.selection import SamplerConfig, Selector
from twin.files import machine, write_results
from twin.task import BUILTIN_TASKS

REPO = Path(__file__).resolve().parents[2]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m planner.motion.bench")
    ap.add_argument("--tasks", nargs="+", default=list(BUILTIN_TASKS))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=4, help="selection seeds to try per task")
    ap.add_argument("--out", default="results/motion_bench")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    rows = []
    for task in args.tasks:
        sel_ = Selector(task)
        sp = SequencePlanner(sel_.ctx.scene, sel_.ctx.perception.P_object)
        used, source = None, None
        for seed in range(args.seeds):  # the planner CLI's --attempts does the same
            sel = sel_.select(SamplerConfig(seed=seed))
            for kp in [sel.key_poses, *sel.alternatives] if sel.feasible else []:
                key = KeyPoses(**{k: np.array(v) for k, v in kp.items()})
                try:
                    sp.plan(key)
                except MotionError as e:
                    print(f"[motion-bench] {task} seed {seed}: {e}; next tuple")
                    continue
                used, source = key, f"full selection, seed {seed}"
                break
            if used is not None:
                break
        if used is None:  # the motion tests' fixed tuple (random search over geometric grasps)
            fixed = REPO / "tests" / "planner" / "motion" / "data" / f"{task}_tuple.json"
            if not fixed.exists():
                rows.append({"name": task, "error": "no feasible tuple"})
                continue
            kp = json.loads(fixed.read_text())["key_poses"]
            used = KeyPoses(**{k: np.array(v) for k, v in kp.items()})
            source = "fixed test tuple (selection found none)"
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = sp.plan(used)
            times.append(time.perf_counter() - t0)
        plan = build_plan(sel_.ctx.scene, used, res)
        v = verify_plan(plan, sel_.ctx.scene)
        m = plan.metrics
        rows.append(
            {
                "name": task,
                "tuple": source,
                "motion_time_s": float(np.median(times)),
                "traj_delta_rad": m["traj_delta_rad"],
                "traj_len_m": m["traj_len_m"],
                "dur_s": m["dur_s"],
                "plan_duration_s": plan.duration,
                "collision_free": v.collision_free,
                "limits_ok": not v.limit_violations,
                "planners": sorted(set(res.planners.values())),
            }
        )
        print(
            f"[motion-bench] {task}: {np.median(times):.2f} s, verified "
            f"{'ok' if v.ok else 'FAILED'}",
            flush=True,
        )
    payload = {
        "command": "make motion-bench",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "rows": rows,
    }
    md = [
        "# Motion benchmark",
        "",
        "`make motion-bench`: tuple from `full` selection (first seed that plans); "
        f"median of {args.repeats} motion generations (goal <= 2 s).",
        "",
        "| task | motion [s] | Traj delta [rad] | Traj len [m] | Dur [s] | plan [s] | verified "
        "| tuple |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r:
            md.append(f"| {r['name']} | failed: {r['error']} | | | | | | |")
        else:
            md.append(
                f"| {r['name']} | {r['motion_time_s']:.2f} | {r['traj_delta_rad']:.2f} | "
                f"{r['traj_len_m']:.2f} | {r['dur_s']:.2f} | {r['plan_duration_s']:.1f} | "
                f"{'yes' if r['collision_free'] and r['limits_ok'] else 'NO'} | {r['tuple']} |"
            )
    write_results(args.out, payload, "\n".join(md) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
