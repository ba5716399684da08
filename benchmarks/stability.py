"""Do the grip stability margins predict what the physics does? `python -m benchmarks.stability`
-> results/stability.{json,md}.

For each case (a task and a selection seed; by default the suite runs whose tuples failed
in the twin or in their rehearsal), the scene selection's ranked tuples (up to --ranks) are
each planned and executed in a lockstep twin by the one executor (executor.replay), and set
beside their grip margins (planner.selection.stability: the torque margin, the pad contact
area). The table says whether the tuples that fail have smaller margins than those that
execute, and how many the ranking term (SceneConfig.w_stability) would rank down.
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import UTC, datetime

import numpy as np

from benchmarks import source_commit

#: (task, seed): suite runs that lost their object in the twin or in every rehearsal
#: (results/bench_rehearse3, results/bench_scene3, docs/failures.md)
CASES = ("suite_easy_12:0", "suite_easy_02:1", "suite_easy_07:1", "suite_medium_11:2",
         "suite_medium_13:2", "suite_medium_14:1", "suite_medium_19:1")  # fmt: skip


def run_case(case: str, ranks: int, strategy: str) -> list[dict]:
    """One row per ranked tuple: its margins and what the twin made of it."""
    from executor.replay import replay_plan
    from planner.api import PlanConfig, Planner
    from planner.motion import MotionError
    from twin.sim import Twin

    task, seed = case.split(":")
    pl = Planner(task)
    sel, _ = pl.select(PlanConfig(seed=int(seed), strategy=strategy), int(seed))
    scene = pl.selector._scene  # the scene selection that ranked them
    rows = []
    for rank, ch in enumerate(sel.tuples[:ranks]):
        # a ChosenTuple carries what the margins read (its grasps, strategy and stages)
        g = {k: float(v[0]) for k, v in scene.grip_margins([ch]).items()}
        row = {"case": case, "rank": rank, "strategy": ch.strategy, "torque": g["torque"],
               "contact_pct": 100 * g["contact_area"]}  # fmt: skip
        try:
            motion = pl.plan_tuple(ch)
        except MotionError as e:
            rows.append(row | {"outcome": "no motion", "note": str(e)[:120]})
            continue
        plan = pl._build(sel, ch, motion, int(seed), rank, motion.time_s)
        rep = replay_plan(plan, Twin(pl.task))
        rows.append(row | {"outcome": "executes" if rep.exec_success else rep.failure,
                           "note": rep.note[:120]})  # fmt: skip
        print(f"[stability] {case} rank {rank} {ch.strategy:9s} torque margin "
              f"{g['torque']:6.1f} contact {row['contact_pct']:3.0f} % -> {rows[-1]['outcome']}",
              flush=True)  # fmt: skip
    return rows


def summarize(rows: list[dict], target: float) -> dict:
    ok = [r for r in rows if r["outcome"] == "executes"]
    bad = [r for r in rows if r["outcome"] not in ("executes", "no motion")]

    def med(rs, k):
        return float(np.median([r[k] for r in rs])) if rs else float("nan")

    return {
        "tuples": len(rows),
        "executed": len(ok),
        "failed": len(bad),
        "torque_median_executed": med(ok, "torque"),
        "torque_median_failed": med(bad, "torque"),
        "contact_median_executed": med(ok, "contact_pct"),
        "contact_median_failed": med(bad, "contact_pct"),
        "failed_below_target": sum(r["torque"] < target for r in bad),
        "executed_below_target": sum(r["torque"] < target for r in ok),
        "failures": {
            c: sum(r["outcome"] == c for r in bad) for c in sorted({r["outcome"] for r in bad})
        },  # fmt: skip
    }


def markdown(doc: dict) -> str:
    s, t = doc["summary"], doc["target"]
    md = [
        "# Grip stability margins against the twin's physics",
        "",
        f"`{doc['command']}` at commit {doc['commit']} on {doc['date']}: the scene "
        f"selection's first {doc['ranks']} ranked tuples of each case, each planned and "
        "executed in a lockstep twin, beside its grip margins (docs/stability.md).",
        "",
        "| | tuples | torque margin (median) | pad contact % (median) |",
        "|---|---|---|---|",
        f"| executed | {s['executed']} | {s['torque_median_executed']:.1f} | "
        f"{s['contact_median_executed']:.0f} |",
        f"| failed | {s['failed']} | {s['torque_median_failed']:.1f} | "
        f"{s['contact_median_failed']:.0f} |",
        "",
        f"Below the ranking term's margin of {t:g}: {s['failed_below_target']} of the "
        f"{s['failed']} failed tuples, {s['executed_below_target']} of the {s['executed']} "
        "executed ones. Failures: "
        + (", ".join(f"{k} {v}" for k, v in s["failures"].items()) or "none")
        + ".",
        "",
        "| case | rank | strategy | torque margin | pad contact % | outcome |",
        "|---|---|---|---|---|---|",
    ]
    for r in doc["rows"]:
        md.append(f"| {r['case']} | {r['rank']} | {r['strategy']} | {r['torque']:.1f} | "
                  f"{r['contact_pct']:.0f} | {r['outcome']} |")  # fmt: skip
    return "\n".join(md) + "\n"


def main(argv=None) -> int:
    import torch

    from planner.selection.sampler import SceneConfig
    from twin.files import write_results

    ap = argparse.ArgumentParser(prog="python -m benchmarks.stability",
                                 description=__doc__.split("\n")[0])  # fmt: skip
    ap.add_argument("cases", nargs="*", default=list(CASES), help="task:seed (default: CASES)")
    ap.add_argument("--ranks", type=int, default=6, help="ranked tuples per case")
    ap.add_argument("--strategy", default="handover")
    ap.add_argument("--out", default="results/stability")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    rows = [r for c in args.cases for r in run_case(c, args.ranks, args.strategy)]
    target = SceneConfig().stability_margin
    commit = source_commit() or "unknown"
    doc = {
        "command": "python -m benchmarks.stability "
        + " ".join(sys.argv[1:] if argv is None else argv),
        "commit": commit,
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "ranks": args.ranks,
        "target": target,
        "summary": summarize(rows, target),
        "rows": rows,
    }
    write_results(args.out, json.loads(json.dumps(doc)), markdown(doc))
    print(f"wrote {args.out}.json / .md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
