"""Motion benchmark: `make motion-bench` -> results/motion_bench.json / .md.

On the built-in tasks and the generated suite (mjcf/tasks/suite/*.xml, when there): the
selection (planner.api.Planner, the API's default mode) approves tuples with their key
configurations; motion plans each of the top-ranked ones from exactly those. Per tuple:
success, Traj delta over the straight joint-space bound of the key configurations it
connects (|q_ho - q_pk|_1 of the holding arm + |q_pl - q_rg|_1 of the receiving arm), Dur
over the time-optimal duration of the same paths at full limits (TOPP-RA, the published
velocities less the cell's margin and the cell's accelerations, no jerk limit), the jerk
bound at every 2 ms sample, the 2 ms verification, and the motion generation time. Rows per
task, per tier and `all` (docs/results.md §4). Also the collision-check throughput: the exact
MuJoCo check against the batched sphere pre-check, on states drawn like OMPL's.
"""

from __future__ import annotations

import argparse
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from benchmarks import REPO
from link.resources import SUITE_DIR
from planner.api import PlanConfig
from planner.handoff import ChosenTuple
from planner.metrics import travel_bound
from planner.motion import MotionError, build_plan
from planner.motion.timing import jerk_ratio, optimal_duration
from planner.motion.verify import verify_plan
from planner.plan import SAMPLE_DT
from twin.files import machine, write_results
from twin.task import BUILTIN_TASKS

SUITE = SUITE_DIR
#: the method's figures (BiCompoDiff, cuRobo minimum-jerk motion), Table I "full"
METHOD = {"traj_delta_rad": 4.57, "dur_s": 1.24}


def tier_of(task: str) -> str:
    p = Path(task)
    if p.suffix != ".xml":
        return "builtin"
    parts = p.stem.split("_")
    return parts[1] if len(parts) > 2 else "suite"


def optimal_dur(plan, vfull, amax) -> float:
    """[s] time-optimal duration at full limits of the paths Dur (docs/metrics.md) times: the
    holding arm's phases from the pick grip to the regrasp grip, the receiving arm's from
    the regrasp grip to the place release; a phase where both arms move counts its slower."""
    H, R = plan.roles["holding"], plan.roles["receiving"]
    i_pick = plan.phase_index("grip", "pick")
    i_rg = plan.phase_index("grip", "regrasp")
    i_pl = plan.phase_index("release", "place")
    total = 0.0
    for arm, lo, hi in ((H, i_pick, i_rg), (R, i_rg, i_pl)):
        for ph in plan.phases[lo:hi]:
            if not ph.is_motion or arm not in ph.arms:
                continue
            total += max(optimal_duration(ph.q[a], vfull, amax) for a in ph.arms)
    return total


def jerk_ok(plan, jmax) -> tuple[bool, float]:
    """(no 2 ms sample over the per-joint jerk bound, the largest ratio)."""
    worst = 0.0
    for ph in plan.phases:
        if ph.is_motion:
            for a in ph.arms:
                worst = max(worst, jerk_ratio(ph.q[a], SAMPLE_DT, jmax))
    return worst <= 1.0 + 1e-6, worst


def check_throughput(planner, n: int = 1000, rounds: int = 3, seed: int = 0) -> dict:
    """Checks per second on n states drawn like OMPL's (uniform in the box around the home
    -> handover segment of the holding arm, widened by pi/2): the exact check alone, the
    batched sphere pre-check alone, and both (sphere first, the exact check for the states
    it does not reject). Medians over alternating rounds (the box is shared)."""
    sp = planner.sequence
    ch, pre = sp.checker, sp.pre
    cell = planner.scene.cell
    H, R = cell.holding_arm, cell.receiving_arm
    home = {a: cell.home(a) for a in (H, R)}
    rng = np.random.default_rng(seed)
    c = cell.handover_center - cell.T_world_base(H)[:3, 3]
    q_ho = home[H] + np.array([np.arctan2(c[1], c[0]) - np.pi / 2, 0.3, 0, 0, 0, 0])
    lo = np.minimum(home[H], q_ho) - np.pi / 2
    hi = np.maximum(home[H], q_ho) + np.pi / 2
    Q = rng.uniform(lo, hi, (n, 6))
    ch.set_state(home)
    pre.context()
    t_exact, t_fast, t_sphere, t_both, exact_hits, rejected = [], [], [], [], None, None
    agree = True
    for _ in range(rounds):
        t0 = time.perf_counter()
        hits = []
        for q in Q:
            ch.set_state({H: q, R: home[R]})
            hits.append(ch.collides())
        t_exact.append(time.perf_counter() - t0)
        exact_hits = np.array(hits)
        t0 = time.perf_counter()
        free = ch.arm_free_fn(H, home)  # what the motion's dense checks use
        fast = [not free(q) for q in Q]
        t_fast.append(time.perf_counter() - t0)
        agree &= bool(np.array_equal(fast, exact_hits))
        ch.set_state(home)
        t0 = time.perf_counter()
        rej = pre.rejects({H: Q, R: home[R]})
        t_sphere.append(time.perf_counter() - t0)
        rejected = rej
        t0 = time.perf_counter()
        rej = pre.rejects({H: Q, R: home[R]})
        for q in Q[~rej]:
            ch.set_state({H: q, R: home[R]})
            ch.collides()
        t_both.append(time.perf_counter() - t0)
    return {
        "states": n,
        "exact_checks_per_s": n / float(np.median(t_exact)),
        "exact_arm_fn_checks_per_s": n / float(np.median(t_fast)),
        "arm_fn_agrees": agree,
        "sphere_checks_per_s": n / float(np.median(t_sphere)),
        "sphere_then_exact_checks_per_s": n / float(np.median(t_both)),
        "colliding_pct": 100.0 * float(exact_hits.mean()),
        "sphere_rejected_pct": 100.0 * float(rejected.mean()),
        "sphere_rejected_exact_free": int((rejected & ~exact_hits).sum()),
    }


def _pct(x) -> float:
    return 100.0 * float(np.mean(x)) if len(x) else float("nan")


def _q(x, p) -> float:
    return float(np.percentile(x, p)) if len(x) else float("nan")


def summarise(name: str, runs: list[dict], tier: str | None = None) -> dict:
    ok = [r for r in runs if r["planned"]]
    times = [r["motion_time_s"] for r in runs]
    row = {
        "name": name,
        "tuples": len(runs),
        "planned": len(ok),
        "success_pct": _pct([r["planned"] for r in runs]),
        "traj_bound_ratio": _q([r["traj_bound_ratio"] for r in ok], 50),
        "dur_optimal_ratio": _q([r["dur_optimal_ratio"] for r in ok], 50),
        "jerk_ok_pct": _pct([r["jerk_ok"] for r in ok]),
        "verified_pct": _pct([r["verified"] for r in ok]),
        "motion_time_s": _q(times, 50),
        "motion_time_p50_s": _q(times, 50),
        "motion_time_p95_s": _q(times, 95),
        "exact_checks_p50": _q([r["exact_checks"] for r in ok], 50),
        "traj_delta_rad": _q([r["traj_delta_rad"] for r in ok], 50),
        "dur_s": _q([r["dur_s"] for r in ok], 50),
        "plan_duration_s": _q([r["plan_duration_s"] for r in ok], 50),
    }
    if tier is not None:
        row["tier"] = tier
    return row


def replay(path: str, log) -> int:
    """Plan the failed tuples stored in a motion-bench results file again (the selection
    is not re-run); prints each outcome."""
    import json

    from planner.api import Planner

    runs = [r for r in json.loads(Path(path).read_text())["runs"] if r.get("tuple")]
    planners = {}
    for r in runs:
        chosen = ChosenTuple.from_dict(r["tuple"])
        pl = planners.get(r["task"]) or planners.setdefault(r["task"], Planner(r["task"]))
        t0 = time.perf_counter()
        try:
            res = pl.plan_tuple(chosen)
            v = verify_plan(build_plan(pl.scene, chosen, res), pl.scene)
            log(f"[replay] {r['task']} seed {r['seed']} tuple {r['rank']}: planned in "
                f"{time.perf_counter() - t0:.2f} s, verified {'ok' if v.ok else 'NO'} "
                f"(was: {r['note']})")  # fmt: skip
        except MotionError as e:
            log(f"[replay] {r['task']} seed {r['seed']} tuple {r['rank']}: FAILED {e}")
    return 0


def run_task(task: str, seeds: int, tuples: int, log) -> list[dict]:
    from planner.api import Planner

    pl = Planner(task)
    sp = pl.sequence
    out = []
    for seed in range(seeds):
        cfg = PlanConfig(seed=seed, trace=False, strategy="handover")
        sel, _ = pl.select(cfg, seed)
        if not sel.tuples:
            log(f"[motion-bench] {task} seed {seed}: no approved tuple ({sel.reason})")
            continue
        for rank, chosen in enumerate(sel.tuples[:tuples]):
            t0 = time.perf_counter()
            try:
                res = pl.plan_tuple(chosen)
            except MotionError as e:
                dt = time.perf_counter() - t0
                out.append({"task": task, "seed": seed, "rank": rank, "planned": False,
                            "note": str(e), "motion_time_s": dt, "tuple": chosen.to_dict(),
                            "blocked": dict(sp.blocked)})  # fmt: skip
                log(f"[motion-bench] {task} seed {seed} tuple {rank}: FAILED {e}")
                continue
            dt = time.perf_counter() - t0
            plan = build_plan(pl.scene, chosen, res, seed=seed)
            v = verify_plan(plan, pl.scene)
            m = plan.metrics
            bound = travel_bound(plan)
            opt = optimal_dur(plan, sp.vfull, sp.amax)
            j_ok, j_worst = jerk_ok(plan, sp.jmax)
            r = {
                "task": task,
                "seed": seed,
                "rank": rank,
                "planned": True,
                "note": "",
                "motion_time_s": dt,
                "traj_delta_rad": m["traj_delta_rad"],
                "traj_bound_rad": bound,
                "traj_bound_ratio": m["traj_delta_rad"] / max(bound, 1e-9),
                "dur_s": m["dur_s"],
                "dur_optimal_s": opt,
                "dur_optimal_ratio": m["dur_s"] / max(opt, 1e-9),
                "jerk_ok": j_ok,
                "jerk_max_ratio": j_worst,
                "verified": v.ok,
                "verify_note": (
                    f"{v.collisions[0][0]} t={v.collisions[0][1]:.3f} s: {v.collisions[0][2].kind} "
                    f"{v.collisions[0][2].geom1} / {v.collisions[0][2].geom2}"
                    if v.collisions
                    else "; ".join(map(str, v.limit_violations[:2]))
                ),
                "max_v_ratio": v.max_v_ratio,
                "plan_duration_s": plan.duration,
                "planners": res.planners,
                "blocked": res.blocked,
                "exact_checks": res.checks.get("exact", 0),
                "fallbacks": res.fallbacks,
            }
            out.append(r)
            log(
                f"[motion-bench] {task} seed {seed} tuple {rank}: {dt:.2f} s, Traj delta "
                f"{r['traj_delta_rad']:.2f} / bound {bound:.2f} rad, Dur {r['dur_s']:.2f} / "
                f"optimal {opt:.2f} s, jerk {j_worst:.3f}, verified {'ok' if v.ok else 'NO'}"
            )
    return out, pl


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.motion")
    ap.add_argument("--tasks", nargs="+", default=None, help="default: built-in + suite")
    ap.add_argument("--seeds", type=int, default=3, help="selection seeds per built-in task")
    ap.add_argument("--suite-seeds", type=int, default=1, help="selection seeds per suite task")
    ap.add_argument("--tuples", type=int, default=3, help="top-ranked tuples per built-in seed")
    ap.add_argument("--suite-tuples", type=int, default=2, help="top-ranked tuples per suite seed")
    ap.add_argument("--no-suite", action="store_true")
    ap.add_argument("--suite-per-tier", type=int, default=None, help="first N suite tasks per tier")
    ap.add_argument("--out", default="results/motion_bench")
    ap.add_argument("--replay", default=None, help="plan the failed tuples of a results file")
    ap.add_argument(
        "--planner",
        choices=("rrt", "ompl"),
        default=None,
        help="the free-space search (default: planner.motion.paths.PLANNER)",
    )
    args = ap.parse_args(argv)
    from planner.motion import paths

    if args.planner:
        paths.PLANNER = args.planner
    if args.replay:
        return replay(args.replay, lambda m: print(m, flush=True))
    import torch

    torch.set_num_threads(1)

    def log(msg):
        print(msg, flush=True)

    if args.tasks:
        tasks = args.tasks
    else:
        tasks = list(BUILTIN_TASKS)
        if SUITE.is_dir() and not args.no_suite:
            per: dict[str, int] = {}
            for p in sorted(SUITE.glob("*.xml")):
                t = tier_of(str(p))
                per[t] = per.get(t, 0) + 1
                if args.suite_per_tier is None or per[t] <= args.suite_per_tier:
                    tasks.append(str(p.relative_to(REPO)))
    runs, throughput, first = [], {}, None
    for task in tasks:
        builtin = tier_of(task) == "builtin"
        seeds = args.seeds if builtin else args.suite_seeds
        try:
            rr, pl = run_task(task, seeds, args.tuples if builtin else args.suite_tuples, log)
        except Exception as e:  # a task that cannot be loaded is reported, not fatal
            log(f"[motion-bench] {task}: {type(e).__name__}: {e}")
            continue
        for r in rr:
            r["tier"] = tier_of(task)
        runs.extend(rr)
        if task in BUILTIN_TASKS:
            throughput[task] = check_throughput(pl)
            log(f"[motion-bench] {task} checks/s: {throughput[task]}")
        first = first or pl
    sp = first.sequence if first is not None else None
    rows = [summarise(t, [r for r in runs if r["task"] == t]) for t in dict.fromkeys(
        r["task"] for r in runs)]  # fmt: skip
    for r in rows:
        r["tier"] = tier_of(r["name"])
    tiers = sorted({r["tier"] for r in runs})
    rows += [summarise(f"tier {t}", [r for r in runs if r["tier"] == t], tier=t) for t in tiers]
    rows.append(summarise("all", runs))
    settings = {}
    if sp is not None:
        cell = first.scene.cell
        settings = {
            "speed_scale": float(sp.vmax[0] / sp.vfull[0]),
            "velocity_margin": cell.velocity_margin,
            "vmax_rad_s": sp.vmax.tolist(),
            "accel_limits": sp.amax.tolist(),
            "jerk_limits": sp.jmax.tolist(),
            "cartesian_speed_m_s": sp.v_tcp,
            "sphere_precheck": sp.cfg.sphere_precheck,
            "selection_mode": PlanConfig().mode,
            "path_planner": paths.PLANNER,
        }
    import os
    import sys

    extra = sys.argv[1:] if argv is None else list(argv)
    command = "make motion-bench" + (
        f" (python -m benchmarks.motion {' '.join(extra)})" if extra else ""
    )
    payload = {
        "command": command,
        "load_average": os.getloadavg(),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "rows": rows,
        "method": METHOD,
        "settings": settings,
        "check_throughput": throughput,
        "runs": runs,
    }
    write_results(args.out, payload, markdown(payload, args))
    return 0


def markdown(p: dict, args) -> str:
    md = [
        "# Motion benchmark",
        "",
        f"`make motion-bench` ({p['date']}): the top-ranked tuples the selection (mode "
        f"`{p['settings'].get('selection_mode', '?')}`, the planning API's default) "
        f"approves ({args.tuples} per seed, {args.seeds} seeds per built-in task; "
        f"{args.suite_tuples} per seed, {args.suite_seeds} seed per suite task), planned "
        "from the selection's key configurations. Traj delta / bound: over the "
        "straight joint-space travel between the key configurations (PK -> HO, RG -> PL); "
        "Dur / optimal: over TOPP-RA's time-optimal duration of the same paths at full limits "
        "(no jerk limit); jerk ok: no 2 ms sample over the per-joint jerk bound. Medians; "
        "timings on a shared 2-core machine (noisy).",
        "",
        f"Command: `{p.get('command', '?')}`; free-space search "
        f"`{p['settings'].get('path_planner', '?')}`; load average at the end "
        f"{' '.join(f'{x:.2f}' for x in p.get('load_average', ()))}.",
        "",
        "| row | tuples | success % | Traj delta [rad] | Traj / bound | Dur [s] | Dur / optimal "
        "| jerk ok % | verified % | motion p50 [s] | motion p95 [s] | plan [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def f(x, d=2):
        return "" if x != x else f"{x:.{d}f}"

    for r in p["rows"]:
        md.append(
            f"| {r['name']} | {r['tuples']} | {f(r['success_pct'], 1)} | "
            f"{f(r['traj_delta_rad'])} | {f(r['traj_bound_ratio'])} | {f(r['dur_s'])} | "
            f"{f(r['dur_optimal_ratio'])} | {f(r['jerk_ok_pct'], 1)} | "
            f"{f(r['verified_pct'], 1)} | {f(r['motion_time_p50_s'])} | "
            f"{f(r['motion_time_p95_s'])} | {f(r['plan_duration_s'], 1)} |"
        )
    m = p["method"]
    md += [
        "",
        f"The method (BiCompoDiff with cuRobo): Traj delta {m['traj_delta_rad']} rad, Dur "
        f"{m['dur_s']} s; ours (row `all`): Traj delta "
        f"{f(p['rows'][-1]['traj_delta_rad'])} rad, Dur {f(p['rows'][-1]['dur_s'])} s.",
        "",
        f"Settings: {p['settings']}",
        "",
        "## Collision checks per second (states drawn like OMPL's)",
        "",
        "exact: set_state + collides; exact, arm fn: `CellChecker.arm_free_fn` (one context, "
        "one arm's joints per check: what the motion's dense checks use; same verdicts).",
        "",
        "| task | exact /s | exact, arm fn /s | same verdicts | sphere /s | sphere then exact /s "
        "| colliding % | sphere rejects % | rejected, exact free |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for t, c in p["check_throughput"].items():
        md.append(
            f"| {t} | {c['exact_checks_per_s']:.0f} | {c['exact_arm_fn_checks_per_s']:.0f} | "
            f"{'yes' if c['arm_fn_agrees'] else 'NO'} | {c['sphere_checks_per_s']:.0f} | "
            f"{c['sphere_then_exact_checks_per_s']:.0f} | {c['colliding_pct']:.1f} | "
            f"{c['sphere_rejected_pct']:.1f} | {c['sphere_rejected_exact_free']} |"
        )
    fails = [r for r in p["runs"] if not r["planned"]]
    if fails:
        md += ["", "## Failed tuples", ""]
        md += [f"- {r['task']} seed {r['seed']} tuple {r['rank']}: {r['note']}" for r in fails]
    return "\n".join(md) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
