"""Benchmark runs split by what the one-arm check says of each task's ends.

    python -m benchmarks.graspable --runs results/bench_random.runs.jsonl [--runs ...]
        [--configs sim ...] [--ends results/graspable_random.json] --out results/graspable_random

The one-arm direct check (planner.direct: 2000 antipodal candidates, analytic IK, the whole
cell's collision check at the pick open and closed, the pre-pick, the place and the
pre-place) is independent of the selection's sampler, filter and ranking. A task whose
pick or place has no free grasp for either arm is one no strategy can do with this gripper
(every strategy picks at the one and places at the other). The report counts, per
configuration, the runs on tasks with both ends graspable and how many of them planned,
succeeded and executed (Wilson 95 % intervals). A plan also proves both ends graspable: a
task the check calls ungraspable but some run planned counts as graspable (the check's
candidates can miss a rare grasp), listed as `check_missed`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from benchmarks.suite import run_key, wilson
from twin.files import machine, write_results


def read_runs(paths: list[Path]) -> list[dict]:
    """The rows of benchmark journals (benchmarks.suite's <out>.runs.jsonl), a run appended
    again (a re-run) counted once, its last row, as benchmarks.suite.Journal loads them."""
    rows = {}
    for p in paths:
        for n, line in enumerate(p.read_text().splitlines(), 1):
            if not line.strip():
                continue
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                raise ValueError(f"{p}:{n}: not a JSON row") from None
            try:
                rows[run_key(r["task_path"], r["config"], r["seed"])] = r
            except (KeyError, TypeError):
                raise ValueError(f"{p}:{n}: not a run (task_path, config, seed)") from None
    return list(rows.values())


def end_verdicts(task_paths: list[str], log=print) -> dict[str, dict]:
    """task path -> {"pick": arms with a free pick grasp, "place": ..., "verdict": the
    one-arm verdict} from planner.direct.check_direct."""
    from planner.direct import check_direct

    out = {}
    for i, p in enumerate(task_paths):
        r = check_direct(p)
        out[p] = {
            "pick": [a for a, n in r.pick_grasps.items() if n > 0],
            "place": [a for a, n in r.place_grasps.items() if n > 0],
            "verdict": r.verdict,
        }
        log(f"[graspable] {i + 1}/{len(task_paths)} {Path(p).stem}: pick {out[p]['pick']}, "
            f"place {out[p]['place']}, one arm: {r.verdict}")  # fmt: skip
    return out


def summarize(rows: list[dict], ends: dict[str, dict]) -> dict:
    """config -> counts over the runs on tasks with both ends graspable and on the others.

    A task's ends count as graspable when the one-arm check finds a free grasp at both, or
    when some run of it (any configuration in `rows`) planned: a plan grasps both ends, and
    the check, 2000 candidates, can miss a rare grasp (`check_missed` lists those tasks)."""
    planned_tasks = {r["task_path"] for r in rows if r["planned"]}

    def by_check(path):
        return bool(ends[path]["pick"] and ends[path]["place"])

    out = {}
    for cfg in dict.fromkeys(r["config"] for r in rows):
        mine = [r for r in rows if r["config"] == cfg]
        ok, bad = [], []
        for r in mine:
            p = r["task_path"]
            (ok if by_check(p) or p in planned_tasks else bad).append(r)
        k_plan = sum(bool(r["planned"]) for r in ok)
        k_succ = sum(r["succ_pct"] > 0 for r in ok)
        k_exec = sum(r["exec_pct"] > 0 for r in ok)
        out[cfg] = {
            "runs": len(mine),
            "graspable_runs": len(ok),
            "planned": k_plan,
            "planned_pct": 100 * k_plan / len(ok) if ok else float("nan"),
            "planned_ci": wilson(k_plan, len(ok)),
            "succ_pct": 100 * k_succ / len(ok) if ok else float("nan"),
            "succ_ci": wilson(k_succ, len(ok)),
            "exec_pct": 100 * k_exec / len(ok) if ok else float("nan"),
            "exec_ci": wilson(k_exec, len(ok)),
            "check_missed": sorted({r["task"] for r in ok if not by_check(r["task_path"])}),
            "ungraspable_runs": len(bad),
            "ungraspable_tasks": sorted({r["task"] for r in bad}),
            "lost_graspable": sorted(
                f"{r['task']} s{r['seed']}: {str(r.get('note', ''))[:120]}"
                for r in ok
                if not r["exec_pct"] > 0
            ),
        }
    return out


def markdown(payload: dict) -> str:
    lines = [
        "# Benchmark runs by what the one-arm check says of the task's ends",
        "",
        f"`{payload['command']}` on {payload['date']}, {payload['machine']}; wall "
        f"{payload['wall_s']:.0f} s.",
        "",
        "Runs read from " + ", ".join(f"`{p}`" for p in payload["runs_files"]) + ". A "
        "task's ends are graspable when the one-arm check (planner.direct, independent of the "
        "selection) finds a free grasp at both for some arm, or when a run of the task "
        "planned (a plan grasps both; the check's 2000 candidates can miss a rare grasp: "
        "`check missed`). Every strategy picks at the one end and places at the other, so a "
        "task with an end neither finds graspable is one no strategy found a way to do.",
        "",
        "| config | runs | both ends graspable | planned % [95 % CI] | Succ % [95 % CI] | "
        "Exec % [95 % CI] | check missed | neither |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def pct(v, ci):
        return f"{v:.1f} [{ci[0]:.0f}, {ci[1]:.0f}]"

    for cfg, s in payload["configs"].items():
        lines.append(
            f"| {cfg} | {s['runs']} | {s['graspable_runs']} | "
            f"{pct(s['planned_pct'], s['planned_ci'])} | {pct(s['succ_pct'], s['succ_ci'])} | "
            f"{pct(s['exec_pct'], s['exec_ci'])} | {len(s['check_missed'])} | "
            f"{s['ungraspable_runs']} |"
        )
    for cfg, s in payload["configs"].items():
        lines += ["", f"`{cfg}`: tasks with an end neither the check nor a plan grasps: "
                  + (", ".join(s["ungraspable_tasks"]) or "none") + "; graspable by a plan "
                  "where the check found none: " + (", ".join(s["check_missed"]) or "none")
                  + "."]  # fmt: skip
        if s["lost_graspable"]:
            lines += ["", f"`{cfg}`: runs on graspable tasks that did not execute:", ""]
            lines += [f"- {x}" for x in s["lost_graspable"]]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.graspable",
                                description=__doc__.splitlines()[0])  # fmt: skip
    p.add_argument("--runs", type=Path, nargs="+", required=True, help="benchmark journals")
    p.add_argument("--configs", nargs="*", help="configurations to report (default: all)")
    p.add_argument("--out", type=Path, required=True, help="results stem (.json, .md)")
    p.add_argument("--ends", type=Path, help="an earlier report's JSON: its tasks' verdicts "
                   "are reused (the check runs only for tasks it lacks)")  # fmt: skip
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    try:
        for f in args.runs:
            if not f.is_file():
                raise ValueError(f"{f}: no such journal")
        rows = read_runs(args.runs)
        known = {}
        if args.ends is not None:
            try:
                known = json.loads(args.ends.read_text())["ends"]
            except (OSError, json.JSONDecodeError, KeyError, TypeError):
                raise ValueError(f"{args.ends}: not a graspable report's JSON") from None
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.configs:
        rows = [r for r in rows if r["config"] in args.configs]
    if not rows:
        print("error: no runs to report", file=sys.stderr)
        return 2
    paths = list(dict.fromkeys(r["task_path"] for r in rows))
    ends = {p: known[p] for p in paths if p in known}
    ends |= end_verdicts([p for p in paths if p not in ends])
    payload = {
        "command": "python -m benchmarks.graspable " + " ".join(argv or sys.argv[1:]),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "wall_s": time.perf_counter() - t0,
        "runs_files": [str(f) for f in args.runs],
        "configs": summarize(rows, ends),
        "ends": ends,
    }
    write_results(args.out, payload, markdown(payload))
    print(f"wrote {args.out}.json/.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
