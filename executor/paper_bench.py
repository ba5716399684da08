"""The paper's comparison tables: `make bench` -> results/bench.json / .md.

For every built-in task and seed, each configuration plans end to end and runs in physics:

- selection in a mode (noebm, full, ho, nomcmc: k = 3, M = 5, N = 200, as the paper's Table I)
  or the adapted ReorientBot baseline (100 pick, 100 place, 100 handover samples: Table II);
- motion generation for the chosen tuple only (a failure counts against Succ, as it would
  for a user: no fallback to the next-ranked tuple here);
- Succ: the finished plan checked at every 2 ms sample (planner.motion.verify: no collision,
  within limits); Exec: the plan replayed in the twin's physics in this process
  (executor.replay: same Twin, servo and grippers as `make sim`, without Zenoh), the object
  within 2 cm and 15 deg of its target and never dropped.

Rows (DESIGN 11 `bench`): one per configuration over all tasks, and one per configuration
and tier (task difficulty). Means of Traj delta, length, duration, confidences, RG cost and
contact areas are over the runs that produced a plan; Succ and Exec are over all runs.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import UTC, datetime

import numpy as np
import torch

from executor.metrics import PLAN_METRICS
from executor.replay import replay_plan
from planner.motion import MotionError, SequencePlanner, build_plan
from planner.motion.sequence import KeyPoses
from planner.motion.verify import verify_plan
from planner.selection import SamplerConfig, Selector
from planner.selection.baseline import ReorientBotBaseline
from twin.files import machine, write_results
from twin.sim import Twin
from twin.task import BUILTIN_TASKS

CONFIGS = ("noebm", "full", "ho", "nomcmc", "reorientbot")
METRICS = (*PLAN_METRICS, "exec_pct")  #: the DESIGN 11 `bench` row keys
NAN = float("nan")


def _grasp_scores(selector: Selector, kp: KeyPoses) -> dict:
    """Discriminator confidence and contact area [%] of the chosen PK and PL grasps."""
    task = selector.ctx.scene.task
    G = np.stack(
        [
            np.linalg.inv(task.T_world_object_init) @ kp.pk,
            np.linalg.inv(task.T_world_object_target) @ kp.pl,
        ]
    )
    conf = selector.disc.score(selector.ctx.perception.P_object, G.astype(np.float32))
    ca = selector.labeler.label(G).contact_area
    return {
        "pk_conf": float(conf[0]),
        "pl_conf": float(conf[1]),
        "pk_ca_pct": 100.0 * float(ca[0]),
        "pl_ca_pct": 100.0 * float(ca[1]),
    }


def run_one(selector: Selector, planner: SequencePlanner, twin: Twin, config: str, seed: int):
    """One end-to-end run -> a row of per-run metrics (NaN where no plan came out)."""
    row = {"config": config, "seed": seed, **{k: NAN for k in METRICS}}
    row.update(succ_pct=0.0, exec_pct=0.0, cf=0, planned=False, note="")
    if config == "reorientbot":
        r = ReorientBotBaseline(selector.ctx, selector.prior, disc=selector.disc).run(seed)
        row.update(cf=r.cf, plan_time_s=r.time_s)
        kp, rg_cost = r.key_poses, NAN
        if kp is None:
            row["note"] = "no collision-free combination"
            return row
    else:
        s = selector.select(SamplerConfig(mode=config, seed=seed))
        row.update(cf=s.cf, plan_time_s=s.timings["total_s"])
        if not s.feasible:
            row["note"] = "no feasible tuple"
            return row
        kp = s.keyposes()
        rg_cost = s.energies["regrasp"]
    row.update(_grasp_scores(selector, kp), rg_cost=rg_cost)
    t0 = time.perf_counter()
    try:
        res = planner.plan(kp)
    except MotionError as e:
        row["note"] = f"motion: {e}"
        return row
    row["motion_time_s"] = time.perf_counter() - t0
    plan = build_plan(selector.ctx.scene, kp, res, seed=seed, settings={"mode": config})
    m = plan.metrics
    row.update(
        planned=True,
        traj_delta_rad=m["traj_delta_rad"],
        traj_len_m=m["traj_len_m"],
        dur_s=m["dur_s"],
    )
    v = verify_plan(plan, selector.ctx.scene)
    row["succ_pct"] = 100.0 if v.ok else 0.0
    rep = replay_plan(plan, twin)
    row.update(
        exec_pct=100.0 if rep.exec_success else 0.0,
        final_pos_err_m=rep.final_pos_err_m,
        final_angle_err_deg=rep.final_angle_err_deg,
        dropped=rep.dropped,
    )
    if not v.ok:
        row["note"] = f"{len(v.collisions)} colliding samples, {len(v.limit_violations)} limits"
    return row


def aggregate(name: str, runs: list[dict], **extra) -> dict:
    planned = [r for r in runs if r["planned"]]
    out = {"name": name, **extra, "runs": len(runs), "planned": len(planned)}
    for k in METRICS:
        src = runs if k in ("succ_pct", "exec_pct", "cf", "plan_time_s") else planned
        v = np.array([r[k] for r in src], float)
        v = v[np.isfinite(v)]
        out[k] = float(v.mean()) if len(v) else NAN
    return out


def _fmt(v, k) -> str:
    if isinstance(v, float) and not np.isfinite(v):
        return "–"
    if k in ("succ_pct", "exec_pct", "pk_ca_pct", "pl_ca_pct", "cf"):
        return f"{v:.1f}"
    return f"{v:.3f}"


def markdown(doc: dict) -> str:
    head = ["config", "tier", "runs", "planned", *METRICS]
    lines = [
        "# Paper tables: configurations end to end",
        "",
        f"`{doc['command']}` on {doc['date']}, {doc['machine']}; wall {doc['wall_s']:.0f} s.",
        "",
        f"Tasks {', '.join(doc['tasks'])}; seeds {doc['seeds']}; k = 3, M = 5, N = 200 "
        "(ReorientBot: 100 x 100 x 100 combinations). Traj delta / length / duration over the "
        "holding arm PK -> HO and the receiving arm RG -> PL (DESIGN 9), means over the runs "
        "that produced a plan (`planned`); Succ % (every 2 ms sample collision-free and within "
        "limits) and Exec % (replayed in the twin's physics: within 2 cm and 15 deg, never "
        "dropped) over all runs. Motion generation is tried on the chosen tuple only.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in doc["rows"]:
        cells = [r["name"], r.get("tier", "all"), str(r["runs"]), str(r["planned"])]
        cells += [_fmt(r[k], k) for k in METRICS]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Per run: `runs` in results/bench.json (task, seed, note when it failed).", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m executor.paper_bench", description=__doc__)
    ap.add_argument("--tasks", nargs="+", default=list(BUILTIN_TASKS))
    ap.add_argument("--seeds", type=int, default=8, help="seeds per task and configuration")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=CONFIGS)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="results/bench")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    t0 = time.time()
    runs = []
    for task in args.tasks:
        selector = Selector(task)
        selector.select(SamplerConfig(pairs=8, k=1, mcmc=1))  # warm-up (lazy inits, caches)
        planner = SequencePlanner(selector.ctx.scene, selector.ctx.perception.P_object)
        twin = Twin(task)
        tier = selector.ctx.scene.task.difficulty
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            for config in args.configs:
                r = run_one(selector, planner, twin, config, seed)
                r.update(task=task, tier=tier)
                runs.append(r)
                print(
                    f"[bench {time.time() - t0:5.0f} s] {task} seed {seed} {config:11s} "
                    f"CF {r['cf']:3d} Traj {r['traj_delta_rad']:.2f} rad succ "
                    f"{r['succ_pct']:.0f} exec {r['exec_pct']:.0f} {r['note']}",
                    flush=True,
                )
    rows = [aggregate(c, [r for r in runs if r["config"] == c]) for c in args.configs]
    for tier in dict.fromkeys(r["tier"] for r in runs):
        for c in args.configs:
            sub = [r for r in runs if r["config"] == c and r["tier"] == tier]
            rows.append(aggregate(c, sub, tier=tier))
    doc = {
        "command": "make bench-table"
        if not sys.argv[1:]
        else " ".join(["python -m executor.paper_bench", *sys.argv[1:]]),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(f"torch threads {args.threads}"),
        "tasks": args.tasks,
        "seeds": args.seeds,
        "wall_s": time.time() - t0,
        "rows": rows,
        "runs": runs,
    }
    write_results(args.out, doc, markdown(doc))
    print(f"[bench] wrote {args.out}.json and {args.out}.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
