"""The method's gap to its paper, term by term: `python -m benchmarks.gap` ->
results/gap.{json,md}.

The paper reports Full at Succ 63.3 % and CF 106 of N = 200 (its Table I); the method's
configuration here reaches much less. Each term below is one difference between the two
set-ups, measured by switching it alone with everything else the same (k = 3, M = 5,
N = 200, one seed per run, the chosen tuple only, Succ = motion planned and every 2 ms
sample free, as the suite's runs):

- the tasks: the three built-in tasks (a cup, a T brick, a brick onto a bridge: the
  paper's kind of task) against the suite's easy tier (more varied fixtures and targets);
- the filter: ours checks every pose the motion visits (the pre-pick, lift, pre-place,
  retreat, the exchange at the handover) besides the key poses; the paper filters the key
  poses with cuRobo's collision check. `key poses only` turns our pre-pose checks off
  (TupleFilter.check_pre_poses), so CF counts what the paper's filter would, and Succ shows
  what the motion then makes of those tuples.

- the grasp prior: the paper samples GraspGen's released checkpoint, ours is trained here
  on the CPU (docs/models/). `antipodal proposals` puts 2 N geometric antipodal grasps on
  the object (planner.grasp.labels.antipodal_candidates) in place of the prior's samples
  (SamplerConfig.proposals): the same k x M guided steps move them by the energies' capped
  gradients with the prior's term off (no eps, no noise), and the same filter, grasp gate
  and ranking follow. Where they do as well as the prior, the learned prior is not what
  the gap is made of.

What remains is the cell (arm bases, reach, the table) and the collision geometry; neither
can be switched here (there is one cell, and no cuRobo), so the table names that residual,
it does not split it.
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import UTC, datetime

import numpy as np

from benchmarks import source_commit
from link.resources import SUITE_DIR
from planner.api import PlanConfig, Planner
from planner.motion.verify import verify_plan
from planner.selection.sampler import SamplerConfig
from twin.files import machine, write_results
from twin.task import BUILTIN_TASKS

#: the paper's Table I, BiCompoDiff-Full
PAPER_FULL = {"succ_pct": 63.3, "cf": 106.0}
#: name -> (check_pre_poses, SamplerConfig.proposals)
VARIANTS = {
    "as built": (True, "prior"),
    "key poses only": (False, "prior"),
    "antipodal proposals": (True, "antipodal"),
    "antipodal, key poses only": (False, "antipodal"),
}


def groups(suite_n: int, builtin_seeds: int) -> dict[str, list[tuple[str, int]]]:
    """Task group -> [(task, seed)]."""
    easy = sorted(SUITE_DIR.glob("suite_easy_*.xml"))[:suite_n]
    return {
        "built-in": [(t, s) for t in BUILTIN_TASKS for s in range(builtin_seeds)],
        "suite easy": [(str(p), 0) for p in easy],
    }


def run_one(planner: Planner, seed: int, pre: bool, proposals: str = "prior") -> dict:
    """One selection and the chosen tuple's motion with the filter's pre-pose checks on or
    off and the grasps from the prior or antipodal candidates -> {cf, feasible, succ}."""
    planner.selector.filter.check_pre_poses = pre
    sc = SamplerConfig(mode="full", proposals=proposals)
    cfg = PlanConfig(mode="full", seed=seed, attempts=1, alternatives=0, trace=False,
                     rehearse=0, sampler=sc)  # fmt: skip
    res = planner.run(cfg)
    sel = res.selection
    succ = bool(res.ok and verify_plan(res.plan, planner.scene).ok)
    return {"cf": int(sel.cf), "feasible": bool(res.feasible), "succ": succ,
            "lost": {k: int(v) for k, v in (sel.lost or {}).items()},
            "note": "" if succ else (res.reason or sel.reason)}  # fmt: skip


def summarize(runs: list[dict]) -> dict:
    n = len(runs)
    stages = sorted({k for r in runs for k in r.get("lost", {})})
    lost = {k: float(np.mean([r.get("lost", {}).get(k, 0) for r in runs])) for k in stages}
    return {
        "runs": n,
        "lost": dict(sorted(lost.items(), key=lambda kv: -kv[1])),
        "cf": float(np.mean([r["cf"] for r in runs])) if n else float("nan"),
        "feasible_pct": 100.0 * sum(r["feasible"] for r in runs) / max(n, 1),
        "succ_pct": 100.0 * sum(r["succ"] for r in runs) / max(n, 1),
    }


def markdown(doc: dict) -> str:
    rows = doc["rows"]
    md = [
        "# The method's gap to its paper, term by term",
        "",
        f"`{doc['command']}` at commit {doc['commit']} on {doc['date']}, {doc['machine']}. "
        "The method's Full configuration (k = 3, M = 5, N = 200), one seed per run, the "
        "chosen tuple only; Succ: motion planned and every 2 ms sample free; CF: feasible "
        "tuples of 200. `key poses only`: the filter's pre-pose checks off (the paper "
        "filters the key poses alone); `antipodal`: geometric antipodal grasps in place of "
        "the prior's samples, moved by the energies alone. benchmarks/gap.py says what each "
        "term is.",
        "",
        "| set-up | tasks | runs | CF | feasible % | Succ % | tuples of 200 lost per filter "
        "(mean, largest 3) |",
        "|---|---|---|---|---|---|---|",
        f"| paper (Table I, Full) | its tasks | – | {PAPER_FULL['cf']:.0f} | – | "
        f"{PAPER_FULL['succ_pct']:.1f} | |",
    ]
    for r in rows:
        lost = ", ".join(f"{k} {v:.0f}" for k, v in list(r["lost"].items())[:3])
        md.append(f"| {r['variant']} | {r['group']} | {r['runs']} | {r['cf']:.1f} | "
                  f"{r['feasible_pct']:.0f} | {r['succ_pct']:.1f} | {lost} |")  # fmt: skip
    t = doc["terms"]
    md += ["", "Term by term (CF; Succ in points):", "", "| term | CF | Succ |", "|---|---|---|"]
    for name, v in t.items():
        md.append(f"| {name} | {v['cf']:+.1f} | {v['succ_pct']:+.1f} |")
    md += [
        "",
        "`tasks`: built-in against suite easy, as built. `filter`: key poses only against as "
        "built, on the built-in tasks. `prior`: antipodal proposals against as built (the "
        "prior's samples against geometric ones; positive: the learned prior does better), "
        "per task group. `residual`: the paper against key poses only on the built-in "
        "tasks: GraspGen's prior against ours, the cell and the collision geometry.",
        "",
    ]
    return "\n".join(md)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.gap",
                                 description=__doc__.split("\n")[0])  # fmt: skip
    ap.add_argument("--suite-n", type=int, default=20, help="suite easy tasks (default all 20)")
    ap.add_argument("--builtin-seeds", type=int, default=3)
    ap.add_argument("--out", default="results/gap")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    commit = source_commit() or "unknown"
    runs = []
    for group, items in groups(args.suite_n, args.builtin_seeds).items():
        planners: dict[str, Planner] = {}
        for task, seed in items:
            pl = planners.get(task) or planners.setdefault(task, Planner(task))
            for variant, (pre, proposals) in VARIANTS.items():
                r = run_one(pl, seed, pre, proposals) | {"task": pl.task.name, "seed": seed,
                                              "group": group, "variant": variant}  # fmt: skip
                runs.append(r)
                print(f"[gap] {group:10s} {r['task']} seed {seed} {variant:25s} CF {r['cf']:3d} "
                      f"{'Succ' if r['succ'] else '-- ' + r['note'][:70]}", flush=True)  # fmt: skip
            if group != "built-in":  # one seed each: free the task's models
                planners.pop(task)
    rows = [
        summarize([r for r in runs if r["group"] == g and r["variant"] == v])
        | {"group": g, "variant": v}
        for g in ("built-in", "suite easy")
        for v in VARIANTS
    ]
    by = {(r["group"], r["variant"]): r for r in rows}

    def diff(a, b):
        return {k: a[k] - b[k] for k in ("cf", "succ_pct")}

    terms = {
        "tasks (built-in vs suite easy)": diff(
            by["built-in", "as built"], by["suite easy", "as built"]
        ),
        "filter (key poses only vs as built)": diff(
            by["built-in", "key poses only"], by["built-in", "as built"]
        ),
        "prior, built-in (as built vs antipodal proposals)": diff(
            by["built-in", "as built"], by["built-in", "antipodal proposals"]
        ),
        "prior, suite easy (as built vs antipodal proposals)": diff(
            by["suite easy", "as built"], by["suite easy", "antipodal proposals"]
        ),
        "prior, key poses only, built-in (prior vs antipodal)": diff(
            by["built-in", "key poses only"], by["built-in", "antipodal, key poses only"]
        ),
        "residual (paper vs key poses only)": diff(PAPER_FULL, by["built-in", "key poses only"]),
    }
    doc = {
        "command": "python -m benchmarks.gap " + " ".join(sys.argv[1:] if argv is None else argv),
        "commit": commit,
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine("torch threads 1"),
        "paper": PAPER_FULL,
        "rows": rows,
        "terms": terms,
        "runs": runs,
    }
    write_results(args.out, json.loads(json.dumps(doc)), markdown(doc))
    print(f"wrote {args.out}.json / .md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
