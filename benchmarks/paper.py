"""The paper's comparison tables on the built-in tasks: `make bench-table` ->
results/bench_builtin.json / .md (the 60-task suite: `make bench`, benchmarks.suite).

For every built-in task and seed, each configuration plans end to end and runs in physics:

- selection in a mode (noebm, full, ho, nomcmc: k = 3, M = 5, N = 200, as the paper's Table I)
  or the adapted ReorientBot baseline (100 pick, 100 place, 100 handover samples: Table II);
- motion generation for the chosen tuple only (a failure counts against Succ, as it would
  for a user: no fallback to the next-ranked tuple here);
- Succ: the finished plan checked at every 2 ms sample (planner.motion.verify: no collision,
  within limits); Exec: the plan replayed in the twin's physics in this process
  (executor.replay: same Twin, servo and grippers as `make sim`, without Zenoh), the object
  within 2 cm and 15 deg of its target and never dropped.

Rows (docs/results.md §2): one per configuration over all tasks, and one per configuration
and tier (task difficulty). Means of Traj delta, length, duration, confidences, RG cost and
contact areas are over the runs that produced a plan; Succ and Exec are over all runs.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from datetime import UTC, datetime

import numpy as np
import torch

from executor.metrics import PLAN_METRICS
from executor.rehearse import Rehearser
from executor.replay import replay_plan
from planner.api import CONFIGS as API_CONFIGS
from planner.api import PlanConfig, Planner, perceived_task, perception_scores
from planner.handoff import MotionConfig
from planner.metrics import travel_bound
from planner.motion.verify import verify_plan
from planner.selection import SamplerConfig
from planner.strategies import PROFILES
from twin.files import machine, write_results
from twin.sim import Twin
from twin.task import BUILTIN_TASKS

CONFIGS = ("noebm", "full", "ho", "nomcmc", "reorientbot")  #: the method's configurations
assert set(CONFIGS) <= set(API_CONFIGS)
METRICS = (*PLAN_METRICS, "exec_pct")  #: the `bench` row keys (docs/results.md §2)
NAN = float("nan")


def parse_config(spec: str) -> PlanConfig:
    """A configuration name, optionally with PlanConfig overrides: "full", "full:k=5",
    "full:k=5,mcmc=3", "scene:strategy=auto", "scene:rehearse=3" (a physics rehearsal of up
    to 3 planned tuples; off unless named), "scene:alternatives=9" (motion tries up to 9
    next-ranked tuples when the chosen one's fails, as `make sim` does; 0 unless named: the
    chosen tuple only, a motion failure counts against Succ). The name of a run's row is the
    whole spec, and means what it meant when the committed rows were measured: `scene` hands
    over (the planner's own default is strategy auto: `sim`, PRESETS, is what `make sim`
    runs; "sim:w_stability=1" adds to it; "sim:perception=cameras" plans from the object's
    pose as the cell's depth cameras see it; "sim:profile=fast" with the fast motion profile,
    MotionConfig.fast(); "sim:half_turn=0" without the gripper's half turns,
    planner.selection.half_turn; "sim:profile=fast,stagger=0" the fast profile without its
    staggered moves, MOTION_FLAGS; "idle_aside=0" the same for the idle arm aside)."""
    name, _, more = spec.partition(":")
    if name in PRESETS:  # a named configuration, with further overrides after it
        spec = PRESETS[name] + ("," + more if more else "")
    mode, _, rest = spec.partition(":")
    kw, scene_kw, motion_kw = {}, {}, {}
    for item in filter(None, rest.split(",")):
        key, _, val = item.partition("=")
        if key in MOTION_FLAGS:  # a motion setting on top of the profile (0 or 1)
            if val not in ("0", "1"):
                raise ValueError(f"configuration '{spec}': {key} must be 0 or 1")
            motion_kw[key] = val == "1"
            continue
        if key in ("ik", "strategy", "perception"):
            kw[key] = val
            continue
        if key == "profile":  # the motion profile (planner.handoff.MotionConfig)
            if val not in PROFILES:
                raise ValueError(f"configuration '{spec}': profile must be one of "
                                 f"{', '.join(PROFILES)}")  # fmt: skip
            kw["motion"] = MotionConfig.for_profile(val) or MotionConfig()
            continue
        if key in SCENE_SETTINGS:
            if mode != "scene":
                raise ValueError(f"configuration '{spec}': {key} is a setting of the scene mode")
            try:
                scene_kw[key] = float(val)
            except ValueError:
                raise ValueError(f"configuration '{spec}': {key} must be a number") from None
            if key in SCENE_FLAGS:
                scene_kw[key] = bool(scene_kw[key])
            continue
        if key not in ("k", "mcmc", "pairs", "rehearse", "alternatives"):
            raise ValueError(
                f"configuration '{spec}': unknown setting '{key}' (k, mcmc, pairs, ik, strategy, "
                f"perception, rehearse, alternatives, {', '.join(SCENE_SETTINGS + MOTION_FLAGS)})"
            )
        try:
            kw[key] = int(val)
        except ValueError:
            raise ValueError(f"configuration '{spec}': {key} must be an integer") from None
    kw.setdefault("rehearse", 0)
    # a configuration names its profile: the sweep's Planner is shared by the configurations
    # of a task, and keeps the motion configuration it was last given
    kw.setdefault("motion", MotionConfig())
    if motion_kw:
        kw["motion"] = replace(kw["motion"], **motion_kw)
    if mode == "scene":  # a row named `scene` hands over, as the committed rows did
        kw.setdefault("strategy", "handover")
    kw.setdefault("alternatives", 0)
    cfg = PlanConfig(mode=mode, attempts=1, trace=False, **kw)
    if scene_kw:
        sc = cfg.sampler_config(cfg.seed)
        cfg = replace(cfg, sampler=replace(sc, scene=replace(sc.scene, **scene_kw)))
    return cfg


#: named configurations: `sim` is what `make sim` and `python -m planner plan` run (the
#: PlanConfig defaults: the strategy chosen per task, up to 9 alternatives when motion
#: fails, and the executor's rehearsal of up to 3 planned tuples)
PRESETS = {"sim": "scene:strategy=auto,rehearse=3,alternatives=9"}

#: the scene mode's ranking settings a configuration may name (SceneConfig fields)
SCENE_SETTINGS = ("w_stability", "stability_margin", "w_conf", "half_turn")
SCENE_FLAGS = ("half_turn",)  #: of those, the on / off ones (0 or 1)
#: the motion settings a configuration may switch on or off (MotionConfig fields)
MOTION_FLAGS = ("stagger", "idle_aside")


def run_one(planner: Planner, twin: Twin, config: str, seed: int, pairs: int | None = None) -> dict:
    """One end-to-end run -> a row of per-run metrics (NaN where no plan came out): the
    planning API with one seed and the chosen tuple only (a motion failure counts against
    Succ, as it would for a user), the 2 ms verification, the execution in physics."""
    row = {"config": config, "seed": seed, **{k: NAN for k in METRICS}}
    row.update(succ_pct=0.0, exec_pct=0.0, cf=0, planned=False, feasible=False, note="")
    row.update(traj_bound_rad=NAN, traj_bound_ratio=NAN)
    cfg = replace(parse_config(config), seed=seed)
    if pairs is not None:  # N tuples (the baseline draws its own fixed number)
        cfg = replace(cfg, pairs=pairs)
    truth = planner  # the task file's world: the 2 ms verification and the execution
    perceived = None
    if cfg.perception == "cameras":  # plan (and rehearse) in the world the cameras saw
        planner, perceived = _perceived(planner, seed)
        row.update(perceived)
    # from the cameras, the rehearsal's twin is built from the plan's estimate (Rehearser)
    rehearse = Rehearser(twin if perceived is None else None) if cfg.rehearse else None
    res = planner.run(cfg, rehearse=rehearse)
    sel = res.selection
    row["feasible"] = res.feasible
    row["rehearsed_out"] = len(res.rehearsed_out)
    row["cf"] = int(sel.cf)
    row["plan_time_s"] = sel.timings["total_s"]
    grip = sel.extra.get("grip") or {}
    if grip:  # the chosen tuple's grip stability (planner.selection.stability; scene mode)
        row.update(grip_torque_margin=grip["torque"], grip_contact_pct=100 * grip["contact_area"])
    if not res.feasible:
        row["note"] = sel.reason
        return row
    if not res.ok:
        stage = "rehearsal" if res.rehearsed_out else "motion"
        row["note"] = f"{stage}: {res.reason if res.rehearsed_out else res.attempts[-1].reason}"
        return row
    plan = res.plan
    m = plan.metrics
    row.update({k: m[k] for k in ("pk_conf", "pl_conf", "pk_ca_pct", "pl_ca_pct", "rg_cost")})
    row.update(
        planned=True,
        strategy=plan.settings.get("strategy", "handover"),
        traj_delta_rad=m["traj_delta_rad"],
        traj_len_m=m["traj_len_m"],
        dur_s=m["dur_s"],
        cycle_s=float(plan.duration),  # the plan home to home (gripper actions not in it)
        motion_time_s=res.motion_time_s,
    )
    bound = travel_bound(plan)
    row.update(traj_bound_rad=bound, traj_bound_ratio=m["traj_delta_rad"] / max(bound, 1e-9))
    # at the limits the plan was timed to (the fast profile's accelerations exceed the cell's)
    v = verify_plan(plan, truth.scene, accel_limits=cfg.motion.accel_limits)
    row["succ_pct"] = 100.0 if v.ok else 0.0
    rep = replay_plan(plan, twin)
    row.update(
        exec_pct=100.0 if rep.exec_success else 0.0,
        final_pos_err_m=rep.final_pos_err_m,
        final_angle_err_deg=rep.final_angle_err_deg,
        dropped=rep.dropped,
        failure=rep.failure,
    )
    if not v.ok:
        row["note"] = f"{len(v.collisions)} colliding samples, {len(v.limit_violations)} limits"
    elif not rep.exec_success:
        row["note"] = f"execution: {rep.note}"
    return row


def _perceived(planner: Planner, seed: int) -> tuple[Planner, dict]:
    """A planner for the task as the depth cameras see it at `seed` (planner.api.perceived_task:
    the object's initial pose registered from two noisy simulated views) and the estimate's
    row keys: its error against the task file's pose (modulo the object's symmetries)."""
    task, est = perceived_task(planner.task, seed=seed)
    sc = perception_scores(planner.task, est)
    keys = {"perc_pos_err_mm": sc["pos_err_mm"], "perc_angle_err_deg": sc["angle_err_deg"],
            "perc_fitness": sc["fitness"], "perc_time_s": sc["timings_s"]["total"]}  # fmt: skip
    return Planner(task, planner.motion, perception=sc), keys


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
        "holding arm PK -> HO and the receiving arm RG -> PL (docs/metrics.md), means over the "
        "runs that produced a plan (`planned`); Succ % (every 2 ms sample collision-free and "
        "within limits) and Exec % (replayed in the twin's physics: within 2 cm and 15 deg, never "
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
    ap = argparse.ArgumentParser(prog="python -m benchmarks.paper", description=__doc__)
    ap.add_argument("--tasks", nargs="+", default=list(BUILTIN_TASKS))
    ap.add_argument("--seeds", type=int, default=8, help="seeds per task and configuration")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=CONFIGS)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="results/bench_builtin")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    t0 = time.time()
    runs = []
    for task in args.tasks:
        planner = Planner(task)
        planner.selector.select(SamplerConfig(pairs=8, k=1, mcmc=1))  # warm-up (lazy inits)
        twin = Twin(planner.task)
        tier = planner.task.difficulty
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            for config in args.configs:
                r = run_one(planner, twin, config, seed)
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
        else " ".join(["python -m benchmarks.paper", *sys.argv[1:]]),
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
