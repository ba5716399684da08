"""IK benchmark (`make ik-bench`): analytic IK vs SubnetIK, the paper's protocol.

1000 mixed queries (800 reachable: FK of random joint vectors within the limits; 200
unreachable: beyond reach) of grasp poses in the base frame. Rows: analytic, mlp_oracle (best
of 8 by FK), mlp_refine (FK refinement, then best of 8). Also the Spearman correlation of the
smoothness cost through SubnetIK vs analytic IK over random reachable 4-pose tuples.
Writes results/ik_bench.json and results/ik_bench.md.
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path

import numpy as np
import torch
from scipy.stats import pearsonr, spearmanr

from planner.kinematics import data
from planner.kinematics.analytic import AnalyticIK, pose_residual_np
from planner.kinematics.fk import fk_np, fk_torch
from planner.kinematics.pose import pose_errors
from planner.kinematics.smooth import smooth_cost
from planner.kinematics.subnetik import DEFAULT_CHECKPOINT, SubnetIK
from twin.cell import load_cell
from twin.files import machine, write_results

PAPER = {  # mixed set, from the paper's appendix table
    "analytic": (80.2, 80.2, 0.0001, 0.031),
    "mlp_oracle": (100.0, 85.1, 3.35, 0.067),
    "mlp_refine": (100.0, 90.1, 2.11, 0.341),
}
SELECT_ROT_WEIGHT = 0.1  #: [m/rad] orientation weight of the best-of-8 selection by FK


def timed(fn, repeats: int):
    """(result of the last call, median wall time [s])."""
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, float(np.median(times))


def mlp_select(ik: SubnetIK, T: torch.Tensor, q_cur: torch.Tensor, steps: int, Tfg) -> torch.Tensor:
    """SubnetIK then best of 8 by FK pose error (all in torch, batched): (B, 6)."""
    with torch.no_grad():
        q = ik.solve(T, q_cur, refine_steps=steps).q
        dp, dr = pose_errors(fk_torch(q, None, Tfg), T.unsqueeze(1))
        j = torch.argmin(dp + SELECT_ROT_WEIGHT * dr, dim=1)
        return q[torch.arange(len(q)), j]


def row(name, subset, returned, q, T, Tfg, t_query):
    """Metrics of one method on one subset: returned (N,) bool, q (N, 6), T (N, 4, 4)."""
    dp, dr = pose_residual_np(fk_np(q, None, Tfg), T)
    succ = returned & (dp <= 0.01)
    return {
        "name": name,
        "subset": subset,
        "n": int(len(T)),
        "return_pct": round(float(100 * returned.mean()), 2),
        "succ_10mm_pct": round(float(100 * succ.mean()), 2),
        "orient_err_deg": float(np.degrees(dr[returned].mean())) if returned.any() else None,
        "pos_err_median_mm": float(1000 * np.median(dp[returned])) if returned.any() else None,
        "time_per_query_ms": round(1000 * t_query, 5),
    }


def spearman_rho(ik, Tfg, rng, n_tuples: int, steps: int) -> dict:
    """Spearman rho of c_smooth through SubnetIK vs analytic IK over random 4-pose tuples.

    Analytic: min over its exact branches. SubnetIK: min over hypotheses kept by a filter:
    `valid` (its validity head, p > 0.5; the primary figure), `all` 8, or `fk_10mm` /
    `fk_30mm` (FK position error of the hypothesis). A row whose filter keeps nothing keeps all.
    """
    T = fk_np(data.random_joints(rng, 4 * n_tuples), None, Tfg)
    an = AnalyticIK(Tfg).solve(T, np.zeros((len(T), 6)))
    with torch.no_grad():
        res = ik.solve(
            torch.as_tensor(T, dtype=torch.float32), torch.zeros(len(T), 6), refine_steps=steps
        )
    qm = res.q.double()
    dp, _ = pose_errors(fk_torch(qm, None, Tfg), torch.as_tensor(T).unsqueeze(1))
    split = lambda x: [x[k::4] for k in range(4)]  # noqa: E731
    c_an = smooth_cost(*split(torch.as_tensor(an.q)), masks=split(torch.as_tensor(an.ok))).numpy()
    filters = {
        "valid": res.valid > 0.5,
        "all": torch.ones_like(dp, dtype=torch.bool),
        "fk_10mm": dp <= 0.01,
        "fk_30mm": dp <= 0.03,
    }
    out = {}
    for name, keep in filters.items():
        keep = keep.clone()
        keep[~keep.any(dim=1)] = True
        c_ml = smooth_cost(*split(qm), masks=split(keep)).numpy()
        out[name] = float(spearmanr(c_an, c_ml).statistic)
        if name == "valid":
            out["pearson_valid"] = float(pearsonr(c_an, c_ml).statistic)
    return out


def md_table(rows, rho: dict, rho_refine: dict, meta) -> str:
    lines = [
        "# IK benchmark",
        "",
        f"`{meta['command']}` on {meta['date']}, {meta['machine']}, torch threads "
        f"{meta['threads']}. Queries are grasp poses in the arm's base frame; {meta['n_reach']} "
        f"reachable (FK of random joints within the limits) + {meta['n_unreach']} unreachable "
        f"(beyond reach by {data.PUSH_RANGE[0] * 100:.0f}-{data.PUSH_RANGE[1] * 100:.0f} cm). "
        "Times are per query, batched over the subset, median of "
        f"{meta['repeats']} runs. Orientation error: mean over returned queries.",
        "",
        "| method | subset | Return % | Succ@10mm % | Orient. [deg] | Time [ms] | paper (mixed) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        pp = PAPER[r["name"]] if r["subset"] == "mixed" else None
        paper = " / ".join(str(x) for x in pp) if pp else ""
        ori = "n/a" if r["orient_err_deg"] is None else f"{r['orient_err_deg']:.4g}"
        lines.append(
            f"| {r['name']} | {r['subset']} | {r['return_pct']:.1f} | {r['succ_10mm_pct']:.1f} "
            f"| {ori} | {r['time_per_query_ms']:.4f} | {paper} |"
        )
    lines += [
        "",
        f"Smoothness-cost fidelity (wrapped L1, PK->HO + RG->PL, each minimised over the branch "
        f"pairs; {meta['n_tuples']} random reachable 4-pose tuples), Spearman rho of SubnetIK vs "
        f"analytic IK: **{rho['valid']:.4f}** with SubnetIK's validity head as the branch filter "
        f"(primary), {rho['all']:.4f} with all 8 hypotheses, {rho['fk_30mm']:.4f} / "
        f"{rho['fk_10mm']:.4f} filtering by FK error <= 30 / 10 mm; with FK refine "
        f"{rho_refine['valid']:.4f} (validity) / {rho_refine['fk_10mm']:.4f} (FK 10 mm).",
        "",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--seed", type=int, default=2024, help="query seed (training uses others)")
    ap.add_argument("--n-reach", type=int, default=800)
    ap.add_argument("--n-unreach", type=int, default=200)
    ap.add_argument("--tuples", type=int, default=1000)
    ap.add_argument("--refine-steps", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("results/ik_bench"))
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)

    cell = load_cell()
    Tfg = cell.T_flange_grasp
    ik = SubnetIK.load(args.checkpoint, Tfg)
    analytic = AnalyticIK(Tfg)
    print(f"[ik-bench] building {args.n_reach} + {args.n_unreach} queries (seed {args.seed})")
    T_r = fk_np(data.random_joints(rng, args.n_reach), None, Tfg)
    T_u = data.beyond_reach_poses(rng, args.n_unreach) @ Tfg
    rows = []
    for subset, T in (("mixed", np.concatenate([T_r, T_u])), ("reachable", T_r)):
        n = len(T)
        q_home = np.tile(cell.home(cell.holding_arm), (n, 1))
        Tt, qt = (
            torch.as_tensor(T, dtype=torch.float32),
            torch.as_tensor(q_home, dtype=torch.float32),
        )
        an, t_an = timed(lambda T=T, q=q_home: analytic.solve(T, q), args.repeats)  # noqa: B023
        dp, dr = pose_residual_np(fk_np(an.q, None, Tfg), T[:, None])
        j = np.argmin(np.where(an.ok, dp + SELECT_ROT_WEIGHT * dr, np.inf), axis=1)
        rows.append(row("analytic", subset, an.ok.any(1), an.q[np.arange(n), j], T, Tfg, t_an / n))
        for name, steps in (("mlp_oracle", 0), ("mlp_refine", args.refine_steps)):
            q, t = timed(lambda s=steps, a=Tt, b=qt: mlp_select(ik, a, b, s, Tfg), args.repeats)  # noqa: B023
            rows.append(row(name, subset, np.ones(n, bool), q.double().numpy(), T, Tfg, t / n))
        for r in rows[-3:]:
            print(f"[ik-bench] {r}")
    rho = spearman_rho(ik, Tfg, np.random.default_rng(args.seed + 1), args.tuples, 0)
    rho_r = spearman_rho(
        ik, Tfg, np.random.default_rng(args.seed + 1), args.tuples, args.refine_steps
    )
    print(f"[ik-bench] smooth-cost Spearman rho {rho} | with refine {rho_r}")

    meta = {
        "command": "make ik-bench"
        if not sys.argv[1:]
        else " ".join(["python -m benchmarks.ik"] + sys.argv[1:]),
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "machine": machine(),
        "threads": args.threads,
        "n_reach": args.n_reach,
        "n_unreach": args.n_unreach,
        "n_tuples": args.tuples,
        "repeats": args.repeats,
    }
    out = {
        **{k: meta[k] for k in ("command", "date", "machine")},
        "rows": rows,
        "smooth_spearman": rho["valid"],
        "smooth_spearman_filters": rho,
        "smooth_spearman_refine": rho_r,
        "threads": args.threads,
        "seed": args.seed,
        "refine_steps": args.refine_steps,
        "checkpoint": str(args.checkpoint.relative_to(Path.cwd()))
        if args.checkpoint.is_relative_to(Path.cwd())
        else str(args.checkpoint),
        "checkpoint_meta": ik.meta,
        "paper_mixed": {
            k: dict(zip(["return_pct", "succ_10mm_pct", "orient_err_deg", "time_per_query_ms"], v))
            for k, v in PAPER.items()
        },
    }
    write_results(args.out, out, md_table(rows, rho, rho_r, meta))
    print(f"[ik-bench] wrote {args.out.with_suffix('.json')} and {args.out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
