"""Selection benchmark: `make select-bench` -> results/select_bench.json / .md.

For each built-in task and seed, every mode (full, ho, noebm, nomcmc) with k = 3, M = 5,
N = 200, and the adapted ReorientBot baseline; reports selection time (median), the mean
smoothness cost of the final candidates and of the chosen tuple, and CF.
"""

from __future__ import annotations

import argparse
from datetime import UTC, datetime

import numpy as np
import torch

from planner.selection import MODES, SamplerConfig, Selector
from planner.selection.baseline import ReorientBotBaseline
from twin.files import machine, write_results
from twin.task import BUILTIN_TASKS


def _finite_mean(v) -> float:
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m planner.selection.bench")
    ap.add_argument("--tasks", nargs="+", default=list(BUILTIN_TASKS))
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--pairs", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--out", default="results/select_bench")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    per = {m: [] for m in (*MODES, "reorientbot")}
    for task in args.tasks:
        sel = Selector(task)
        sel.select(SamplerConfig(pairs=8, k=1, mcmc=1))  # warm-up (lazy inits, caches)
        for seed in range(args.seeds):
            for mode in MODES:
                s = sel.select(SamplerConfig(mode=mode, pairs=args.pairs, seed=seed))
                row = {
                    "task": task,
                    "seed": seed,
                    "time_s": s.timings["total_s"],
                    "sample_s": s.timings["sample_s"],
                    "filter_s": s.timings["filter_s"],
                    "smooth_mean": s.mean_terms["smooth"],
                    "smooth_chosen": s.energies.get("smooth", float("nan")),
                    "cf": s.cf,
                }
                per[mode].append(row)
                print(
                    f"[select-bench] {task} seed {seed} {mode:7s} {row['time_s']:.2f} s "
                    f"smooth {row['smooth_mean']:.2f} (chosen {row['smooth_chosen']:.2f}) "
                    f"CF {s.cf}",
                    flush=True,
                )
            if not args.no_baseline and seed < 2:
                base = ReorientBotBaseline(sel.ctx, sel.prior, disc=sel.disc)
                b = base.run(seed=seed)
                per["reorientbot"].append(
                    {
                        "task": task,
                        "seed": seed,
                        "time_s": b.time_s,
                        "smooth_chosen": b.score,
                        "smooth_mean": float("nan"),
                        "cf": b.cf,
                        "checked": b.checked,
                        "ik_feasible": b.ik_feasible,
                    }
                )
                print(
                    f"[select-bench] {task} seed {seed} reorientbot {b.time_s:.2f} s score "
                    f"{b.score:.2f} CF {b.cf}/{b.checked} checked",
                    flush=True,
                )
    rows = []
    for mode, rs in per.items():
        if not rs:
            continue
        rows.append(
            {
                "name": mode,
                "time_s": float(np.median([r["time_s"] for r in rs])),
                "sample_s": float(np.median([r.get("sample_s", r["time_s"]) for r in rs])),
                "smooth_cost": float(np.nanmean([r["smooth_mean"] for r in rs]))
                if mode != "reorientbot"
                else float("nan"),
                "smooth_cost_chosen": _finite_mean([r["smooth_chosen"] for r in rs]),
                "found": int(sum(np.isfinite(r["smooth_chosen"]) for r in rs)),
                "cf": float(np.mean([r["cf"] for r in rs])),
                "runs": len(rs),
            }
        )
    payload = {
        "command": "make select-bench",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(f"torch threads {args.threads}"),
        "settings": {
            "k": 3,
            "mcmc": 5,
            "pairs": args.pairs,
            "seeds": args.seeds,
            "tasks": args.tasks,
        },
        "rows": rows,
        "runs": per,
    }
    md = [
        "# Selection benchmark",
        "",
        f"`make select-bench`: tasks {', '.join(args.tasks)}, {args.seeds} seeds, k = 3, M = 5, "
        f"N = {args.pairs}, torch threads {args.threads}. Time: median wall time of one "
        "selection (sampling + exact filter + ranking). Smooth: mean wrapped-L1 smoothness cost "
        "[rad] of the final candidates (chosen tuple in brackets). CF: mean collision-free "
        "tuples. ReorientBot: CF among its 1000 best-scored of 10^6 combinations; its smooth is "
        "the chosen combination's total L1 joint displacement; it ignores dual-arm collisions "
        "and the held object, as in the paper.",
        "",
        "| mode | time [s] | sampling [s] | smooth [rad] | CF | runs with a tuple |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        md.append(
            f"| {r['name']} | {r['time_s']:.2f} | {r['sample_s']:.2f} | "
            f"{r['smooth_cost']:.2f} ({r['smooth_cost_chosen']:.2f}) | {r['cf']:.1f} | "
            f"{r['found']}/{r['runs']} |"
        )
    md += [
        "",
        "Per task (mean over seeds):",
        "",
        "| task | mode | smooth [rad] | CF |",
        "|---|---|---|---|",
    ]
    for task in args.tasks:
        for mode, rs in per.items():
            rt = [r for r in rs if r["task"] == task]
            if rt:
                key = "smooth_chosen" if mode == "reorientbot" else "smooth_mean"
                sm = _finite_mean([r[key] for r in rt])
                md.append(f"| {task} | {mode} | {sm:.2f} | {np.mean([r['cf'] for r in rt]):.1f} |")
    write_results(args.out, payload, "\n".join(md) + "\n")
    print(f"wrote {args.out}.json / .md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
