"""One-arm direct pick-and-place check: can a single arm do the task without a handover?

python -m planner.direct [--suite mjcf/tasks/suite] [--out results/suite] [TASK ...]

For each task, geometric grasps on the object (DirectConfig.n_candidates antipodal
candidates, kept when they pass the grasp labels of planner.grasp.labels) are tried with
each arm in turn, keeping the grasp fixed relative to the object
(g_PL = T_target T_init^-1 g_PK): the arm must have an analytic IK branch
(planner.kinematics.AnalyticIK) that is collision free in the whole cell
(planner.motion.collision.CellChecker, the other arm at home) at the pick (open to the
pre-grasp width, and closed on the object: pads that close into a support's edge or a bin
wall are caught there), at the pre-pick
(backed off along the approach by the motion generator's pre-grasp offset), at the place
holding the object and at the pre-place. The joint cost of a feasible grasp is the smallest
wrapped L1 joint distance between a free pick branch and a free place branch: a lower bound
of the arm's travel from pick to place (the real path is at least as long).

Verdicts: `infeasible` (no grasp and arm pass), `costly` (the cheapest feasible grasp needs
more than COSTLY_L1_RAD of joint travel: more than the method's whole dual-arm Traj delta,
6.03-6.26 rad in the paper), else `direct` (a single arm could plausibly do it).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from planner.grasp.labels import GraspLabeler, antipodal_candidates
from planner.grasp.objects import from_trimesh_parts
from planner.handoff import MotionConfig, held_width
from planner.kinematics import AnalyticIK
from planner.motion.collision import CellChecker, Held
from planner.motion.keyconfig import wrapped_l1
from twin.cell import ARMS
from twin.files import machine, write_results
from twin.gripper import gripper_geometry
from twin.scene import build_scene
from twin.task import Task, TaskError, load_task

COSTLY_L1_RAD = 6.0  #: [rad] direct pick -> place joint travel above which it is costly
STAGES = ("pick_ik", "pick_collision", "place_ik", "place_collision")


@dataclass(frozen=True)
class DirectConfig:
    n_candidates: int = 2000  #: antipodal grasp candidates drawn per task
    seed: int = 0
    costly_l1_rad: float = COSTLY_L1_RAD
    pregrasp_offset: float = MotionConfig.pregrasp_offset  #: [m]
    clearance: float = MotionConfig.pregrasp_clearance  #: [m] opening beyond the held width
    #: the pick also checked with the fingers closed on the object (False: open only, as
    #: results/suite before 2026-12-22 was made: it counted grasps whose pads close into the
    #: support as free)
    check_closed: bool = True


@dataclass
class DirectResult:
    task: str
    difficulty: str
    n_grasps: int  #: geometric grasps tried (labelled good), per arm
    feasible_grasps: dict  #: arm -> grasps with free IK at both ends
    lost: dict  #: arm -> stage -> grasps failing there (pick and place checked separately)
    pick_grasps: dict = field(default_factory=dict)  #: arm -> grasps free at pick + pre-pick
    place_grasps: dict = field(default_factory=dict)  #: arm -> grasps free at place + pre-place
    arm: str | None = None  #: arm of the cheapest feasible grasp
    cost_l1_rad: float | None = None  #: [rad] its wrapped L1 pick -> place joint distance
    max_joint_rad: float | None = None  #: [rad] its largest single-joint change
    branch_change: bool | None = None  #: pick and place on different IK branches
    verdict: str = "infeasible"  #: infeasible | costly | direct
    notes: list = field(default_factory=list)

    @property
    def ends_graspable(self) -> bool:
        """Some arm can pick, some arm can place (what a handover plan needs at its ends)."""
        return (
            max(self.pick_grasps.values(), default=0) > 0
            and max(self.place_grasps.values(), default=0) > 0
        )

    @property
    def hard_for_direct(self) -> bool:
        return self.verdict in ("infeasible", "costly")


def _backed(T: np.ndarray, d: float) -> np.ndarray:
    out = T.copy()
    out[..., :3, 3] -= d * T[..., :3, 2]
    return out


def object_grasps(task: Task, cfg: DirectConfig) -> tuple[np.ndarray, np.ndarray]:
    """(grasps T_object_grasp (G, 4, 4) that pass the geometric labels, cloud (1024, 3))."""
    obj = from_trimesh_parts(task.name, task.object_parts(), task.object_mass)
    rng = np.random.default_rng(cfg.seed)
    P, _ = obj.sample_surface(1024, rng)
    T = antipodal_candidates(obj, cfg.n_candidates, rng)
    labels = GraspLabeler(obj).label(T)
    return T[labels.ok], P


def check_direct(task: Task | str | Path, cfg: DirectConfig | None = None) -> DirectResult:
    """Run the one-arm direct pick-and-place check on one task."""
    cfg = cfg or DirectConfig()
    task = task if isinstance(task, Task) else load_task(task)
    scene = build_scene(task)
    cell = scene.cell
    checker = CellChecker(scene)
    ik = AnalyticIK(cell.T_flange_grasp)
    stroke = gripper_geometry().stroke
    G, P = object_grasps(task, cfg)
    T0, T1 = task.T_world_object_init, task.T_world_object_target
    res = DirectResult(task.name, task.difficulty, len(G), {}, {})
    best = None
    for arm in ARMS:
        other = [a for a in ARMS if a != arm][0]
        home = {other: cell.home(other)}
        Tb = np.linalg.inv(cell.T_world_base(arm))
        ref = np.repeat(cell.home(arm)[None], len(G), 0)
        poses = {"pk": T0 @ G, "pl": T1 @ G}
        poses["pre_pk"] = _backed(poses["pk"], cfg.pregrasp_offset)
        poses["pre_pl"] = _backed(poses["pl"], cfg.pregrasp_offset)
        sol = {k: ik.solve(Tb @ v, ref) if len(G) else None for k, v in poses.items()}
        lost = dict.fromkeys(STAGES, 0)
        n_ok = n_pk = n_pl = 0
        for i in range(len(G)):
            G_inv = np.linalg.inv(G[i])
            w = held_width(G_inv, P)
            pre_w = min(stroke, w + cfg.clearance)
            ctx_pk = {"width": {arm: pre_w, other: stroke}, "T_world_object": T0}
            # holding at the place, and the fingers closed on the object at the pick
            ctx_pl = {"width": {arm: w, other: stroke}, "held": Held(arm, G_inv)}
            free = {}
            for key, pre, ctx, stage in (
                ("pk", "pre_pk", ctx_pk, "pick"),
                ("pl", "pre_pl", ctx_pl, "place"),
            ):
                s, sp = sol[key], sol[pre]
                if not (s.ok[i].any() and sp.ok[i].any()):
                    lost[f"{stage}_ik"] += 1
                    continue
                f = checker.free_branches(arm, s.q[i], s.ok[i], home, **ctx)
                # and with the fingers closed (pads that close into a support's edge or a bin
                # wall: free open, not closed)
                if key == "pk" and cfg.check_closed:
                    f &= checker.free_branches(arm, s.q[i], s.ok[i], home, **ctx_pl)
                if (
                    not f.any()
                    or not checker.free_branches(arm, sp.q[i], sp.ok[i], home, **ctx).any()
                ):
                    lost[f"{stage}_collision"] += 1
                    continue
                free[key] = np.flatnonzero(f)
            n_pk += "pk" in free
            n_pl += "pl" in free
            if len(free) < 2:
                continue
            n_ok += 1
            qa, qb = sol["pk"].q[i][free["pk"]], sol["pl"].q[i][free["pl"]]
            D = wrapped_l1(qa[:, None, :], qb[None, :, :])
            a, b = np.unravel_index(np.argmin(D), D.shape)
            if best is None or D[a, b] < best[0]:
                dq = np.abs(np.remainder(qa[a] - qb[b] + np.pi, 2 * np.pi) - np.pi)
                best = (float(D[a, b]), arm, float(dq.max()), bool(free["pk"][a] != free["pl"][b]))
        res.pick_grasps[arm] = n_pk
        res.place_grasps[arm] = n_pl
        res.feasible_grasps[arm] = n_ok
        res.lost[arm] = lost
    if len(G) == 0:
        res.notes.append("no geometric grasp passed the labels")
    if best is not None:
        res.cost_l1_rad, res.arm, res.max_joint_rad, res.branch_change = best
        res.verdict = "costly" if best[0] > cfg.costly_l1_rad else "direct"
    return res


# ----------------------------------------------------------------------------- report


def summarize(results: list[DirectResult]) -> dict:
    def frac(rs):
        return round(sum(r.hard_for_direct for r in rs) / len(rs), 3) if rs else None

    tiers = {}
    for t in ("easy", "medium", "hard"):
        rs = [r for r in results if r.difficulty == t]
        if rs:
            tiers[t] = {
                "tasks": len(rs),
                "infeasible": sum(r.verdict == "infeasible" for r in rs),
                "costly": sum(r.verdict == "costly" for r in rs),
                "direct": sum(r.verdict == "direct" for r in rs),
                "infeasible_or_costly_frac": frac(rs),
                "ends_graspable": sum(r.ends_graspable for r in rs),
            }
    costs = [r.cost_l1_rad for r in results if r.cost_l1_rad is not None]
    return {
        "tasks": len(results),
        "infeasible": sum(r.verdict == "infeasible" for r in results),
        "costly": sum(r.verdict == "costly" for r in results),
        "direct": sum(r.verdict == "direct" for r in results),
        "infeasible_or_costly_frac": frac(results),
        "ends_graspable": sum(r.ends_graspable for r in results),
        "median_feasible_cost_l1_rad": round(float(np.median(costs)), 3) if costs else None,
        "tiers": tiers,
    }


def markdown(payload: dict) -> str:
    s = payload["summary"]
    lines = [
        "# suite: one-arm direct pick-and-place check",
        "",
        f"`{payload['command']}` on {payload['date']}, {payload['machine']}; wall "
        f"{payload['wall_s']:.0f} s.",
        "",
        "Can one arm pick the object with a grasp g and place it at the target with the same "
        "grasp, with collision-free analytic IK (whole cell, the other arm at home) at the "
        "pick (open to the pre-grasp width and closed on the object), the pre-pick "
        f"({payload['config']['pregrasp_offset']} m back along the "
        "approach), the place and the pre-place? Grasps: "
        f"{payload['config']['n_candidates']} antipodal candidates per task, kept when they "
        "pass the geometric grasp labels; both arms tried. Cost: the smallest wrapped L1 joint "
        "distance between a free pick and a free place branch (a lower bound of the travel). "
        f"**costly**: cost > {payload['config']['costly_l1_rad']} rad (more than the method's "
        "whole dual-arm Traj delta in the paper, 6.03-6.26 rad).",
        "",
        f"**Infeasible or costly: {s['infeasible'] + s['costly']} of {s['tasks']} tasks "
        f"({100 * s['infeasible_or_costly_frac']:.0f} %)**: {s['infeasible']} infeasible, "
        f"{s['costly']} costly, {s['direct']} direct; median cost of the feasible ones "
        f"{s['median_feasible_cost_l1_rad']} rad.",
        "",
        f"Both ends graspable (some arm has a free pick grasp, some arm a free place grasp: "
        f"what a handover plan needs): {s['ends_graspable']} of {s['tasks']} tasks.",
        "",
        "| tier | tasks | infeasible | costly | direct | infeasible_or_costly_pct "
        "| ends_graspable |",
        "|---|---|---|---|---|---|---|",
    ]
    for t, v in s["tiers"].items():
        lines.append(
            f"| {t} | {v['tasks']} | {v['infeasible']} | {v['costly']} | {v['direct']} | "
            f"{100 * v['infeasible_or_costly_frac']:.0f} | {v['ends_graspable']} |"
        )
    lines += [
        "",
        "Per task: grasps tried; grasps free at the pick, at the place and at both, for the "
        "left/right arm; the cheapest feasible grasp's arm, cost, largest joint change and "
        "whether pick and place use different IK branches.",
        "",
        "| task | grasps | pick L/R | place L/R | both L/R | verdict | arm | cost_l1_rad "
        "| max_joint_rad | branch_change |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in payload["rows"]:
        cost = "–" if r["cost_l1_rad"] is None else f"{r['cost_l1_rad']:.2f}"
        mj = "–" if r["max_joint_rad"] is None else f"{r['max_joint_rad']:.2f}"
        lr = {k: "/".join(str(r[k][a]) for a in ARMS)
              for k in ("pick_grasps", "place_grasps", "feasible_grasps")}  # fmt: skip
        lines.append(
            f"| {r['name']} | {r['n_grasps']} | {lr['pick_grasps']} | {lr['place_grasps']} | "
            f"{lr['feasible_grasps']} | {r['verdict']} | {r['arm'] or '–'} | {cost} | {mj} | "
            f"{r['branch_change'] if r['arm'] else '–'} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    import time

    p = argparse.ArgumentParser(prog="python -m planner.direct", description=__doc__.split("\n")[0])
    p.add_argument("tasks", nargs="*", help="task names or files (default: the suite)")
    p.add_argument("--suite", type=Path, default=None, help="folder of suite_*.xml task files")
    p.add_argument("--out", type=Path, default=Path("results/suite"), help="path stem")
    p.add_argument("--candidates", type=int, default=DirectConfig.n_candidates)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    cfg = DirectConfig(n_candidates=args.candidates, seed=args.seed)
    try:
        paths = list(args.tasks)
        if args.suite is not None or not paths:
            folder = args.suite or Path("mjcf/tasks/suite")
            found = sorted(folder.glob("suite_*.xml"), key=_suite_order)
            if not found:
                raise TaskError(folder, "no suite_*.xml task files (python -m twin.suite generate)")
            paths += found
        tasks = [load_task(t) for t in paths]
    except TaskError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    results = []
    for task in tasks:
        r = check_direct(task, cfg)
        results.append(r)
        cost = "-" if r.cost_l1_rad is None else f"{r.cost_l1_rad:.2f} rad"
        print(f"{r.task}: {r.verdict:10s} cost {cost}; of {r.n_grasps} grasps pick "
              f"{r.pick_grasps}, place {r.place_grasps}, both {r.feasible_grasps}",
              flush=True)  # fmt: skip
    rows = [
        {"name": r.task, **{k: v for k, v in asdict(r).items() if k != "task"},
         "ends_graspable": r.ends_graspable}
        for r in results
    ]  # fmt: skip
    cmd = "python -m planner.direct " + " ".join(argv if argv is not None else sys.argv[1:])
    payload = {
        "command": cmd.strip(),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "wall_s": round(time.perf_counter() - t0, 1),
        "config": asdict(cfg),
        "summary": summarize(results),
        "rows": rows,
    }
    write_results(args.out, payload, markdown(payload))
    s = payload["summary"]
    print(f"infeasible or costly: {s['infeasible'] + s['costly']}/{s['tasks']} "
          f"({s['infeasible_or_costly_frac']}); wrote {args.out}.json/.md")  # fmt: skip
    return 0


def _suite_order(p: Path):
    parts = p.stem.split("_")
    tier = {"easy": 0, "medium": 1, "hard": 2}.get(parts[1] if len(parts) > 2 else "", 3)
    return (tier, p.stem)


if __name__ == "__main__":
    sys.exit(main())
