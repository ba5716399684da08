"""A snapshot per execution-failure class (executor.metrics.FAILURE_CLASSES) for docs/.

    python -m benchmarks.failures [--out docs/failures] [--cases TASK:SEED:RANK ...]

Each case is a suite task, a selection seed and the rank of the tuple to plan (the default
cases are tuples the benchmarks saw fail). The tuple is planned, executed in a lockstep twin
(executor.replay: the one executor), classified (executor.metrics.failure_class) and the
twin's state where the execution ended rendered offscreen to `<out>/<class>.png`; the first
case of each class is kept. `<out>/index.json` lists every case with its class and note.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

#: (task, seed, rank): tuples whose execution failed in the suite's runs (2026-12-22)
DEFAULT_CASES = (
    "suite_easy_12:0:1",  # the bottle dropped as the pads exchange it
    "suite_easy_12:0:2",  # the arms fight at the regrasp: tracking abort
    "suite_easy_12:0:3",  # the bottle turned in the holding hand
    "suite_medium_13:0:0",  # the T brick tips after its release
    "suite_easy_01:0:0",
)


def run_case(planners: dict, case: str):
    """(class, note, twin) of one case."""
    from executor.replay import replay_plan
    from planner.api import PlanConfig, Planner
    from twin.sim import Twin

    task, seed, rank = case.split(":")
    seed, rank = int(seed), int(rank)
    pl = planners.get(task) or planners.setdefault(task, Planner(task))
    sel, _ = pl.select(PlanConfig(seed=seed, strategy="handover"), seed)
    if rank >= len(sel.tuples):
        return "", f"{case}: only {len(sel.tuples)} tuples", None
    chosen = sel.tuples[rank]
    motion = pl.plan_tuple(chosen)
    plan = pl._build(sel, chosen, motion, seed, rank, motion.time_s)
    tw = Twin(pl.task)
    rep = replay_plan(plan, tw)
    return rep.failure, rep.note, tw


def main(argv=None) -> int:
    from twin.files import atomic_write
    from twin.render import render, write_png

    p = argparse.ArgumentParser(prog="python -m benchmarks.failures", description=__doc__)
    p.add_argument("--out", default="docs/failures")
    p.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES))
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    planners, index, seen = {}, [], set()
    for case in a.cases:
        cls, note, tw = run_case(planners, case)
        entry = {"case": case, "failure": cls or "(executed)", "note": note}
        if cls and cls not in seen and tw is not None:
            seen.add(cls)
            name = cls.replace(" ", "_")
            write_png(out / f"{name}.png", render(tw.model, tw.data, width=640, height=480))
            entry["snapshot"] = f"{name}.png"
        index.append(entry)
        print(f"[failures] {case}: {entry['failure']} {note[:100]}", flush=True)
    doc = {"command": "python -m benchmarks.failures " + " ".join(argv or []), "cases": index}
    atomic_write(out / "index.json", json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
