"""Perception benchmark: the object's initial pose from the two simulated depth cameras.

python -m benchmarks.perception [--quick] [--seeds 0 1] [--out results/perception_bench]
(`make perception-bench`; QUICK=1 for --quick)

For the built-in tasks and the suite's easy and medium tasks (--quick: 4 per tier,
suite_<tier>_00, 05, 10, 15), each seed renders both cameras with the D435 noise model at the
home state and runs twin.perceive_cameras.estimate_object_pose. Only the initial pose can be
seen (the object sits there; the target is a pose, not a thing). The errors are against the
task file's initial pose, the rotation modulo the object's symmetries
(twin.perceive_cameras.object_symmetries; the raw angle is kept too). Goal: p95 <= 5 mm and
3 deg. The load (/proc/loadavg) is recorded before and after, beside the timings.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from link.resources import MJCF_DIR
from twin.cameras import CameraRig
from twin.files import machine, write_results
from twin.perceive_cameras import (
    _home_data,
    estimate_object_pose,
    object_symmetries,
    pose_errors,
)
from twin.scene import build_scene

BUILTIN = ("cup", "t_brick", "bridge_brick")
QUICK_IDS = (0, 5, 10, 15)
GOAL_POS_MM, GOAL_ROT_DEG = 5.0, 3.0


def task_list(quick: bool) -> list[tuple[str, str]]:
    """(task, tier) pairs: the built-in tasks (tier 'builtin'), then suite easy and medium."""
    out = [(t, "builtin") for t in BUILTIN]
    for tier in ("easy", "medium"):
        ids = QUICK_IDS if quick else range(20)
        out += [(f"suite_{tier}_{i:02d}", tier) for i in ids]
    return out


def loadavg() -> list[float]:
    try:
        return [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return [float(x) for x in os.getloadavg()]


def run_one(task: str, tier: str, seeds) -> list[dict]:
    scene = build_scene(task)
    sym = object_symmetries(scene.task)
    data = _home_data(scene)
    runs = []
    with CameraRig(scene) as rig:
        gt = {c.name: rig.object_mask(data, c) for c in rig.cameras}
        for seed in seeds:
            t0 = time.perf_counter()
            row = {"task": task, "tier": tier, "seed": int(seed)}
            try:
                est = estimate_object_pose(scene, seed=seed, data=data, rig=rig)
            except RuntimeError as e:
                row.update(ok=False, note=str(e), time_s=time.perf_counter() - t0)
                runs.append(row)
                continue
            T0 = scene.task.T_world_object_init
            e_pos, e_rot = pose_errors(est.T_world_object, T0, sym)
            _, e_raw = pose_errors(est.T_world_object, T0, None)
            iou = {}
            for name, m in est.masks.items():
                u = (m | gt[name]).sum()
                iou[name] = float((m & gt[name]).sum() / u) if u else float("nan")
            row.update(
                ok=True,
                note="",
                pos_err_mm=1e3 * e_pos,
                rot_err_deg=e_rot,
                rot_err_raw_deg=e_raw,
                fitness=est.fitness,
                rmse_mm=1e3 * est.rmse_m,
                free_space_violation=est.free_space_violation,
                points=len(est.clouds["object"]),
                view_points={c.name: len(est.clouds[c.name]) for c in rig.cameras},
                object_pixels={n: int(m.sum()) for n, m in gt.items()},
                mask_iou=iou,
                symmetries=len(sym.rotations),
                symmetry_axis=sym.axis is not None,
                time_s=est.timings_s["total"],
                timings_s=est.timings_s,
            )
            runs.append(row)
    return runs


def _pct(v, q) -> float:
    v = [x for x in v if np.isfinite(x)]
    return float(np.percentile(v, q)) if v else float("nan")


def summarize(name: str, runs: list[dict]) -> dict:
    ok = [r for r in runs if r["ok"]]
    pos = [r["pos_err_mm"] for r in ok]
    rot = [r["rot_err_deg"] for r in ok]
    return {
        "name": name,
        "runs": len(runs),
        "estimated": len(ok),
        "pos_err_p50_mm": _pct(pos, 50),
        "pos_err_p95_mm": _pct(pos, 95),
        "pos_err_max_mm": _pct(pos, 100),
        "rot_err_p50_deg": _pct(rot, 50),
        "rot_err_p95_deg": _pct(rot, 95),
        "rot_err_max_deg": _pct(rot, 100),
        "within_goal_pct": 100.0
        * sum(r["pos_err_mm"] <= GOAL_POS_MM and r["rot_err_deg"] <= GOAL_ROT_DEG for r in ok)
        / max(1, len(runs)),
        "fitness_p50": _pct([r["fitness"] for r in ok], 50),
        "time_p50_s": _pct([r["time_s"] for r in ok], 50),
        "time_max_s": _pct([r["time_s"] for r in ok], 100),
    }


def markdown(payload: dict) -> str:
    lines = [
        "# Perception benchmark",
        "",
        f"`{payload['command']}` on {payload['date']}, {payload['machine']}; load "
        f"{payload['loadavg_before']} before, {payload['loadavg_after']} after (1, 5, 15 min).",
        "",
        "The object's initial pose from two simulated D435 depth cameras (docs/perception.md): "
        "errors against the task file's pose, the rotation modulo the object's symmetries. "
        f"Goal: p95 <= {GOAL_POS_MM:g} mm and {GOAL_ROT_DEG:g} deg.",
        "",
        "| rows | runs | pos p50 / p95 / max [mm] | rot p50 / p95 / max [deg] | within goal | "
        "fitness p50 | time p50 / max [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in payload["rows"]:
        lines.append(
            f"| {r['name']} | {r['estimated']}/{r['runs']} | {r['pos_err_p50_mm']:.1f} / "
            f"{r['pos_err_p95_mm']:.1f} / {r['pos_err_max_mm']:.1f} | {r['rot_err_p50_deg']:.1f} / "
            f"{r['rot_err_p95_deg']:.1f} / {r['rot_err_max_deg']:.1f} | "
            f"{r['within_goal_pct']:.0f} % | {r['fitness_p50']:.3f} | {r['time_p50_s']:.1f} / "
            f"{r['time_max_s']:.1f} |"
        )
    lines += [
        "",
        "| task | seed | pos [mm] | rot [deg] (raw) | fitness | points (views) | mask IoU | "
        "time [s] | note |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in payload["runs"]:
        if not r["ok"]:
            lines.append(f"| {r['task']} | {r['seed']} | | | | | | | {r['note']} |")
            continue
        views = ", ".join(str(v) for v in r["view_points"].values())
        iou = ", ".join(f"{v:.2f}" for v in r["mask_iou"].values())
        lines.append(
            f"| {r['task']} | {r['seed']} | {r['pos_err_mm']:.1f} | {r['rot_err_deg']:.1f} "
            f"({r['rot_err_raw_deg']:.1f}) | {r['fitness']:.3f} | {r['points']} ({views}) | "
            f"{iou} | {r['time_s']:.1f} | |"
        )
    if payload.get("exec"):
        lines += ["", *exec_markdown(payload["exec"])]
    return "\n".join(lines) + "\n"


def exec_section(sweep: dict, truth: str = "sim", cameras: str = "sim:perception=cameras") -> dict:
    """Suite Exec with and without the cameras, from a suite sweep (benchmarks.suite) that ran
    both configurations on the same tasks and seeds: per tier, Exec of each with its Wilson
    interval, their ratio (goal >= 0.9), the camera runs' pose errors, and the runs that
    executed from the task file's pose but not from the cameras."""
    from benchmarks.suite import wilson

    runs = sweep["runs"]
    by = {(r["task"], r["seed"], r["config"]): r for r in runs}
    keys = sorted({(r["task"], r["seed"]) for r in runs if r["config"] == cameras
                   and (r["task"], r["seed"], truth) in by})  # fmt: skip
    tiers = sorted({by[k + (cameras,)]["tier"] for k in keys})
    rows = []
    for tier in ["all", *tiers]:
        ks = [k for k in keys if tier == "all" or by[k + (cameras,)]["tier"] == tier]
        row = {"tier": tier, "runs": len(ks)}
        for name, cfg in (("truth", truth), ("cameras", cameras)):
            n = sum(by[k + (cfg,)]["exec_pct"] > 0 for k in ks)
            row[f"exec_{name}_pct"] = 100.0 * n / max(1, len(ks))
            row[f"exec_{name}_ci"] = wilson(n, len(ks))
        row["ratio"] = row["exec_cameras_pct"] / max(row["exec_truth_pct"], 1e-9)
        cam = [by[k + (cameras,)] for k in ks]
        pos = [r["perc_pos_err_mm"] for r in cam if r.get("perc_pos_err_mm") is not None]
        rot = [r["perc_angle_err_deg"] for r in cam if r.get("perc_angle_err_deg") is not None]
        row.update(pos_p50_mm=_pct(pos, 50), pos_p95_mm=_pct(pos, 95), pos_max_mm=_pct(pos, 100),
                   rot_p50_deg=_pct(rot, 50), rot_p95_deg=_pct(rot, 95),
                   rot_max_deg=_pct(rot, 100))  # fmt: skip
        rows.append(row)

    def err(k):
        r = by[k + (cameras,)]
        return {"task": k[0], "seed": k[1], "note": r["note"],
                "pos_err_mm": r.get("perc_pos_err_mm"),
                "angle_err_deg": r.get("perc_angle_err_deg")}  # fmt: skip

    lost = [
        err(k)
        for k in keys
        if by[k + (truth,)]["exec_pct"] > 0 and not by[k + (cameras,)]["exec_pct"] > 0
    ]
    gained = [
        err(k)
        for k in keys
        if by[k + (cameras,)]["exec_pct"] > 0 and not by[k + (truth,)]["exec_pct"] > 0
    ]
    return {"command": sweep.get("command", ""), "date": sweep.get("date", ""),
            "machine": sweep.get("machine", ""), "truth": truth, "cameras": cameras,
            "rows": rows, "lost": lost, "gained": gained}  # fmt: skip


def exec_markdown(ex: dict) -> list[str]:
    lines = [
        "## Suite Exec with and without the cameras",
        "",
        f"From the suite sweep `{ex['command']}` ({ex['date']}, {ex['machine']}): each task and "
        f"seed planned in `{ex['truth']}` (the task file's pose) and in `{ex['cameras']}` (the "
        "object's pose registered from the two noisy simulated cameras; the plan and its "
        "rehearsal in that world, the 2 ms verification and the execution in the task file's), "
        "executed in the twin's physics. Goal: Exec from the cameras >= 0.9 x Exec from the "
        "task file's pose on the easy and medium tiers.",
        "",
        "| tier | runs | Exec, task file's pose [95 % CI] | Exec, cameras [95 % CI] | ratio | "
        "pose error p50 / p95 / max [mm] | [deg] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in ex["rows"]:
        ct, cc = r["exec_truth_ci"], r["exec_cameras_ci"]
        lines.append(
            f"| {r['tier']} | {r['runs']} | {r['exec_truth_pct']:.1f} [{ct[0]:.0f}, {ct[1]:.0f}] | "
            f"{r['exec_cameras_pct']:.1f} [{cc[0]:.0f}, {cc[1]:.0f}] | {r['ratio']:.2f} | "
            f"{r['pos_p50_mm']:.1f} / {r['pos_p95_mm']:.1f} / {r['pos_max_mm']:.1f} | "
            f"{r['rot_p50_deg']:.1f} / {r['rot_p95_deg']:.1f} / {r['rot_max_deg']:.1f} |"
        )
    lines.append("")
    for what, items in (("Executed from the task file's pose, not from the cameras", ex["lost"]),
                        ("Executed from the cameras, not from the task file's pose",
                         ex["gained"])):  # fmt: skip
        if not items:
            continue
        lines += [f"{what}:", ""]
        for r in items:
            e = ("" if r["pos_err_mm"] is None else
                 f" (estimate {r['pos_err_mm']:.1f} mm, {r['angle_err_deg']:.1f} deg)")  # fmt: skip
            lines.append(f"- {r['task']} seed {r['seed']}{e}: {r['note'] or 'executed'}")
        lines.append("")
    return lines


def run_bench(quick: bool, seeds, out: str | Path | None, command: str, sweep=None) -> dict:
    load0 = loadavg()
    t0 = time.perf_counter()
    runs = []
    for task, tier in task_list(quick):
        for r in run_one(task, tier, seeds):
            runs.append(r)
            if r["ok"]:
                print(
                    f"{task} seed {r['seed']}: {r['pos_err_mm']:.1f} mm, {r['rot_err_deg']:.1f} deg"
                    f", fitness {r['fitness']:.3f}, {r['time_s']:.1f} s",
                    flush=True,
                )
            else:
                print(f"{task} seed {r['seed']}: {r['note']}", flush=True)
    rows = [summarize("all", runs)]
    for tier in ("builtin", "easy", "medium"):
        sub = [r for r in runs if r["tier"] == tier]
        if sub:
            rows.append({**summarize(tier, sub), "tier": tier})
    payload = {
        "command": command,
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(f"load avg {load0[0]:.1f} at the start, one process"),
        "loadavg_before": load0,
        "loadavg_after": loadavg(),
        "wall_s": time.perf_counter() - t0,
        "quick": quick,
        "seeds": [int(s) for s in seeds],
        "suite": str(MJCF_DIR / "tasks" / "suite"),
        "goal": {"pos_err_p95_mm": GOAL_POS_MM, "rot_err_p95_deg": GOAL_ROT_DEG},
        "rows": rows,
        "runs": runs,
    }
    if sweep is not None:
        payload["exec"] = exec_section(sweep)
    if out is not None:
        write_results(out, payload, markdown(payload))
    a = rows[0]
    print(
        f"all: pos p50 {a['pos_err_p50_mm']:.1f} p95 {a['pos_err_p95_mm']:.1f} mm; rot p50 "
        f"{a['rot_err_p50_deg']:.1f} p95 {a['rot_err_p95_deg']:.1f} deg; time p50 "
        f"{a['time_p50_s']:.1f} s; load {load0} -> {payload['loadavg_after']}"
    )
    return payload


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.perception", description=__doc__.splitlines()[0]
    )
    p.add_argument("--quick", action="store_true", help="4 suite tasks per tier")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="noise seeds")
    p.add_argument("--out", default="results/perception_bench", help="path stem for .json/.md")
    p.add_argument(
        "--exec", default=None, metavar="SWEEP_JSON",
        help="a suite sweep of sim and sim:perception=cameras (benchmarks.suite --configs sim "
        "sim:perception=cameras): adds suite Exec with and without the cameras",
    )  # fmt: skip
    args = p.parse_args(argv)
    cmd = "python -m benchmarks.perception" + (" --quick" if args.quick else "")
    if args.seeds != [0, 1]:
        cmd += " --seeds " + " ".join(map(str, args.seeds))
    sweep = None
    if args.exec is not None:
        try:
            sweep = json.loads(Path(args.exec).read_text())
            exec_section(sweep)
        except (OSError, ValueError, KeyError, TypeError) as e:
            print(f"error: --exec {args.exec}: not a readable suite sweep ({e})", file=sys.stderr)
            return 2
        cmd += f" --exec {args.exec}"
    run_bench(args.quick, args.seeds, args.out, cmd, sweep)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
