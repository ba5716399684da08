"""Selection benchmark: `make select-bench` -> results/select_bench.json / .md.

For each task and seed, every mode: the method's (full, ho, noebm, nomcmc with k = 3,
M = 5, N = 200) and `scene` (planner.selection.scene, the planner's default), and the
adapted ReorientBot baseline on the built-in tasks; reports per mode the selection time
(median and 95th percentile), the mean smoothness cost of the final candidates and of the
chosen tuple, CF (with a 95 % interval of its mean) and the share of runs with a feasible
tuple (`feasible_pct`, Wilson 95 % interval). `--suite` adds the generated suite
(mjcf/tasks/suite/*.xml, `--suite-seeds` seeds each) with rows per tier.
"""

from __future__ import annotations

import argparse
import math
import sys
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

from link.resources import SUITE_DIR
from planner.api import PlanConfig, Planner
from planner.selection import MODES, SCENE
from twin.files import machine, write_results
from twin.task import BUILTIN_TASKS

SUITE = SUITE_DIR


def _finite_mean(v) -> float:
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else float("nan")


def wilson(k: int, n: int, z: float = 1.96) -> list[float]:
    """Wilson score interval [lo, hi] [%] of k successes in n trials."""
    if n == 0:
        return [float("nan"), float("nan")]
    p = k / n
    d = 1 + z**2 / n
    c = (p + z**2 / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / d
    return [100 * max(0.0, c - h), 100 * min(1.0, c + h)]


def mean_ci(v) -> list[float]:
    """95 % interval of the mean (normal approximation) [lo, hi]."""
    v = np.asarray(v, float)
    if len(v) < 2:
        return [float("nan"), float("nan")]
    h = 1.96 * v.std(ddof=1) / math.sqrt(len(v))
    return [float(v.mean() - h), float(v.mean() + h)]


def row_name(mode: str, tier: str) -> str:
    """A row's name, one per (mode, task group): `full / built-in`, `scene / suite hard`."""
    return f"{mode} / {'built-in' if tier in ('builtin', 'built-in') else 'suite ' + tier}"


def summarize(name: str, rs: list[dict], tier: str | None = None) -> dict:
    """The row of one mode's runs (`name` its mode) on the built-in tasks (tier None) or
    one suite tier: named by both (row_name), with `mode`, `tier` and `set` apart too, and
    the machine's load and stolen CPU over its runs (medians)."""
    t = np.array([r["time_s"] for r in rs])
    found = int(sum(r["feasible"] for r in rs))
    row = {
        "name": row_name(name, tier or "builtin"),
        "mode": name,
        "tier": tier or "built-in",
        "set": "built-in" if tier is None else "suite",
        "time_s": float(np.median(t)),
        "time_p95_s": float(np.percentile(t, 95)),
        "sample_s": float(np.median([r.get("sample_s", r["time_s"]) for r in rs])),
        "smooth_cost": _finite_mean([r["smooth_mean"] for r in rs]),
        "smooth_cost_chosen": _finite_mean([r["smooth_chosen"] for r in rs]),
        "cf": float(np.mean([r["cf"] for r in rs])),
        "cf_ci95": mean_ci([r["cf"] for r in rs]),
        "feasible_pct": 100.0 * found / len(rs),
        "feasible_ci95": wilson(found, len(rs)),
        "runs": len(rs),
        "load_avg": _median_of(rs, "load_avg"),
        "steal_ms_per_s": _median_of(rs, "steal_ms_per_s"),
    }
    return row


def _median_of(rs: list[dict], key: str) -> float:
    v = [r[key] for r in rs if r.get(key) is not None]
    return float(np.median(v)) if v else float("nan")


class LoadMeter:
    """The 1-minute load average at the end of a measurement and the CPU time the
    hypervisor took during it (/proc/stat steal) [ms per s of wall time]."""

    def __init__(self, clock=None):
        import time

        from executor.stream import read_steal_s

        self.read, self.clock = read_steal_s, clock or time.monotonic
        self.s0, self.t0 = self.read(), self.clock()

    def done(self) -> dict:
        import os

        s1, dt = self.read(), self.clock() - self.t0
        steal = (None if s1 is None or self.s0 is None or dt <= 0
                 else 1000.0 * (s1 - self.s0) / dt)  # fmt: skip
        return {"load_avg": os.getloadavg()[0], "steal_ms_per_s": steal}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.selection")
    ap.add_argument("--tasks", nargs="+", default=list(BUILTIN_TASKS))
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--modes", nargs="+", default=[*MODES, SCENE])
    ap.add_argument("--suite", action="store_true", help="add mjcf/tasks/suite/*.xml")
    ap.add_argument("--suite-seeds", type=int, default=2)
    ap.add_argument(
        "--suite-per-tier", type=int, default=0, help="the first N tasks of each tier (0: all)"
    )
    ap.add_argument("--suite-modes", nargs="+", default=["full", "noebm", SCENE])
    ap.add_argument("--pairs", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--out", default="results/select_bench")
    ap.add_argument(
        "--merge",
        action="store_true",
        help="keep the runs of --out for the (task, mode) pairs not measured now (re-measure "
        "one mode after a change without re-running the others)",
    )
    args = ap.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    torch.set_num_threads(args.threads)
    jobs = [(t, "builtin", args.seeds, args.modes) for t in args.tasks]
    if args.suite:
        per_tier: dict[str, int] = {}
        for p in sorted(SUITE.glob("suite_*.xml")):
            tier = p.stem.split("_")[1]
            per_tier[tier] = per_tier.get(tier, 0) + 1
            if args.suite_per_tier and per_tier[tier] > args.suite_per_tier:
                continue
            jobs.append((str(p), tier, args.suite_seeds, args.suite_modes))
    runs: list[dict] = []
    modes_seen: list[str] = []
    if args.merge and Path(args.out).with_suffix(".json").exists():
        import json

        old = json.loads(Path(args.out).with_suffix(".json").read_text())
        todo = {(Path(t).stem, m) for t, _, _, ms in jobs for m in ms}
        runs = [r for r in old["runs"] if (r["task"], r["mode"]) not in todo]
        for r in runs:
            if r["mode"] not in modes_seen:
                modes_seen.append(r["mode"])
        args.merged_from = old["command"]
    for task, tier, seeds, modes in jobs:
        planner = Planner(task)
        warm = PlanConfig(mode="full", pairs=8, k=1, mcmc=1, trace=False, threads=None)
        planner.select(warm, 0)  # warm-up (lazy inits, caches)
        name = planner.task.name
        for seed in range(seeds):
            for mode in modes:
                # `scene` hands over, as in the committed rows (PlanConfig's default: auto)
                cfg = PlanConfig(mode=mode, pairs=args.pairs, trace=False, threads=None,
                                 strategy="handover")  # fmt: skip
                meter = LoadMeter()
                s, _ = planner.select(cfg, seed)
                load = meter.done()
                row = {
                    "task": name,
                    "tier": tier,
                    "mode": mode,
                    "seed": seed,
                    "time_s": s.timings["total_s"],
                    "sample_s": s.timings["sample_s"],
                    "filter_s": s.timings["filter_s"],
                    "smooth_mean": s.mean_terms.get("smooth", float("nan")),
                    "smooth_chosen": s.energies.get("smooth", float("nan")),
                    "cf": s.cf,
                    "n": s.n,
                    "feasible": bool(s.feasible),
                    "roles": list(s.best.roles) if s.best else [],
                    "note": s.reason,
                    **load,
                }
                runs.append(row)
                if mode not in modes_seen:
                    modes_seen.append(mode)
                print(
                    f"[select-bench] {name} seed {seed} {mode:7s} {row['time_s']:.2f} s "
                    f"smooth {row['smooth_mean']:.2f} (chosen {row['smooth_chosen']:.2f}) "
                    f"CF {s.cf}/{s.n}" + ("" if s.feasible else f" -- {s.reason}"),
                    flush=True,
                )
            if tier == "builtin" and not args.no_baseline and seed < 2:
                cfg = PlanConfig(mode="reorientbot", trace=False, threads=None)
                meter = LoadMeter()
                b, _ = planner.select(cfg, seed)
                load = meter.done()
                runs.append(
                    {
                        "task": name,
                        "tier": tier,
                        "mode": "reorientbot",
                        "seed": seed,
                        "time_s": b.timings["total_s"],
                        "smooth_chosen": b.extra["score"],
                        "smooth_mean": float("nan"),
                        "cf": b.cf,
                        "n": b.n,
                        "feasible": bool(b.feasible),
                        "ik_feasible": b.extra["ik_feasible"],
                        **load,
                    }
                )
                if "reorientbot" not in modes_seen:
                    modes_seen.append("reorientbot")
                print(
                    f"[select-bench] {name} seed {seed} reorientbot {b.timings['total_s']:.2f} s "
                    f"score {b.extra['score']:.2f} CF {b.cf}/{b.n} checked",
                    flush=True,
                )
        _write(args, runs, modes_seen)  # after every task: a long run keeps what it has
    print(f"wrote {args.out}.json / .md")
    return 0


def _write(args, runs: list[dict], modes: list[str]) -> None:
    rows = []
    for mode in modes:
        rs = [r for r in runs if r["mode"] == mode and r["tier"] == "builtin"]
        if rs:
            rows.append(summarize(mode, rs))
    tiers = sorted({r["tier"] for r in runs} - {"builtin"})
    for tier in tiers:
        for mode in modes:
            rs = [r for r in runs if r["mode"] == mode and r["tier"] == tier]
            if rs:
                rows.append(summarize(mode, rs, tier))
    payload = {
        "command": "python -m benchmarks.selection " + " ".join(args.argv),
        "merged_with": getattr(args, "merged_from", None),  # runs kept from this command
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(f"torch threads {args.threads}"),
        "settings": {
            "k": 3,
            "mcmc": 5,
            "pairs": args.pairs,
            "seeds": args.seeds,
            "tasks": args.tasks,
            "modes": args.modes,
            "suite": bool(args.suite),
            "suite_seeds": args.suite_seeds if args.suite else 0,
            "suite_modes": args.suite_modes if args.suite else [],
            "suite_per_tier": args.suite_per_tier if args.suite else 0,
        },
        "rows": rows,
        "runs": runs,
    }

    def ci(v, fmt="{:.0f}"):
        return "–" if not np.isfinite(v[0]) else f"[{fmt.format(v[0])}, {fmt.format(v[1])}]"

    md = [
        "# Selection benchmark",
        "",
        f"`{payload['command']}`: built-in tasks {', '.join(args.tasks)}, {args.seeds} seeds"
        + (
            f"; suite mjcf/tasks/suite ({args.suite_per_tier or 'all'} tasks per tier, "
            f"{args.suite_seeds} seeds, modes {', '.join(args.suite_modes)})"
            if args.suite
            else ""
        )
        + f"; k = 3, M = 5, N = {args.pairs}, torch threads {args.threads}, on a shared "
        "2-core machine (timings are noisy: load is the 1-minute load average after each "
        "selection, steal the CPU time the hypervisor took during it, both medians over the "
        "row's runs). A row is named by its mode and its tasks: the built-in tasks or a "
        "suite tier. Time: wall time "
        "of one selection (median, p95). Smooth: mean wrapped-L1 smoothness cost [rad] of the "
        "final candidates (chosen tuple in brackets). CF: mean collision-free tuples (95 % "
        "interval of the mean); for `scene` the tuples it built and checked (up to N per "
        "batch). Feasible: runs with a feasible tuple (Wilson 95 %). `scene` is the "
        "scene-aware selection (planner/selection/scene.py), the planner's default; "
        "ReorientBot: CF among its 1000 best-scored of 10^6 combinations, its smooth the "
        "chosen combination's total L1 joint displacement; it ignores dual-arm collisions "
        "and the held object, as in the paper.",
        "",
        "| row | time [s] | p95 [s] | smooth [rad] | CF | CF 95 % | feasible [%] "
        "| feasible 95 % | runs | load | steal [ms/s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        md.append(
            f"| {r['name']} | {r['time_s']:.2f} | "
            f"{r['time_p95_s']:.2f} | {r['smooth_cost']:.2f} ({r['smooth_cost_chosen']:.2f}) | "
            f"{r['cf']:.1f} | {ci(r['cf_ci95'], '{:.1f}')} | {r['feasible_pct']:.0f} | "
            f"{ci(r['feasible_ci95'])} | {r['runs']} | {r.get('load_avg', float('nan')):.1f} | "
            f"{r.get('steal_ms_per_s', float('nan')):.0f} |"
        )
    md += ["", "Per built-in task (mean over seeds):", "", "| task | mode | smooth [rad] | CF | "
           "feasible |", "|---|---|---|---|---|"]  # fmt: skip
    for task in dict.fromkeys(r["task"] for r in runs if r["tier"] == "builtin"):
        for mode in modes:
            rt = [r for r in runs if r["task"] == task and r["mode"] == mode]
            if rt:
                key = "smooth_chosen" if mode == "reorientbot" else "smooth_mean"
                sm = _finite_mean([r[key] for r in rt])
                cf = np.mean([r["cf"] for r in rt])
                fe = sum(r["feasible"] for r in rt)
                md.append(f"| {task} | {mode} | {sm:.2f} | {cf:.1f} | {fe}/{len(rt)} |")
    write_results(args.out, payload, "\n".join(md) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())
