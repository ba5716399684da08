"""The k-ablation of the method (its appendix figure): full mode with k = 1..10 guided steps
over the suite, end to end, plotted.

    python -m benchmarks.ablation [--quick] [--ks 1 2 ... 10] [--seeds 1] [--workers 2]
        [--out results/k_ablation]      -> results/k_ablation.{json,md,png} (+ .runs.jsonl)

Each point is a configuration `full:k=<k>` of the suite sweep (benchmarks.suite: same
runs, same journal, resumable); the plot shows, against k, Traj delta, CF, Succ % and
Exec % (with their Wilson 95 % intervals), the grasp confidences and contact areas, the
regrasp cost and the selection time.
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import numpy as np

from benchmarks.suite import suite_tasks, sweep

PANELS = (
    ("traj_delta_rad", "Traj Δ [rad]"),
    ("cf", "CF (of N)"),
    ("succ_pct", "Succ / Exec [%]"),
    ("pk_conf", "confidence PK / PL"),
    ("pk_ca_pct", "contact area PK / PL [%]"),
    ("rg_cost", "RG cost"),
    ("plan_time_s", "selection time [s]"),
)
PAIRED = {"succ_pct": "exec_pct", "pk_conf": "pl_conf", "pk_ca_pct": "pl_ca_pct"}


def k_of(name: str) -> int:
    return int(name.split("k=")[1].split(",")[0])


def plot(doc: dict) -> bytes:
    """PNG bytes of the ablation (rows over all tasks, one per k)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted((r for r in doc["rows"] if "tier" not in r), key=lambda r: k_of(r["name"]))
    ks = np.array([k_of(r["name"]) for r in rows])
    fig, axes = plt.subplots(2, 4, figsize=(14, 6.5), constrained_layout=True)
    for ax, (key, label) in zip(axes.flat, PANELS):
        y = np.array([r[key] for r in rows], float)
        ax.plot(ks, y, "o-", label=key.split("_")[0].upper())
        if key == "succ_pct":
            lo, hi = np.array([r["succ_ci95"] for r in rows]).T
            ax.fill_between(ks, lo, hi, alpha=0.2)
        if key in PAIRED:
            y2 = np.array([r[PAIRED[key]] for r in rows], float)
            ax.plot(ks, y2, "s--", label=PAIRED[key].split("_")[0].upper())
            ax.legend(fontsize=8)
        ax.set_xlabel("k (guided steps)")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    ax = axes.flat[-1]
    ax.axis("off")
    ax.text(
        0,
        0.9,
        f"full mode, M = 5, N = 200\n{len(doc['tasks'])} suite tasks x {len(doc['seeds'])} "
        f"seed(s)\n{doc['date']}\n{doc['command']}",
        fontsize=8,
        va="top",
    )
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


APPENDIX = ("full", "full:ik=analytic_fd", "noebm")
#: the method's appendix table: Traj delta [rad] and inference time [s] per configuration
PAPER_APPENDIX = {
    "full:ik=analytic_fd": (6.26, 123.90),
    "full": (6.03, 3.12),
    "noebm": (7.10, 0.11),
}


def appendix(tasks, args, cmd: str) -> int:
    """Smoothness gradient through SubnetIK vs the analytic IK by finite differences vs none."""
    from benchmarks.suite import markdown
    from twin.files import atomic_write

    out = args.out if args.out != "results/k_ablation" else "results/appendix_ik"
    doc = sweep(tasks, list(APPENDIX), list(range(args.seeds)), out, args.workers,
                pairs=args.pairs, progress=not args.no_progress, command=cmd)  # fmt: skip
    lines = ["", "## Beside the method's appendix table", "",
             "| config | Traj Δ [rad] | Traj len [m] | Dur [s] | selection [s] | "
             "paper Traj Δ [rad] | paper time [s] |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in doc["rows"]:
        if "tier" in r:
            continue
        pd, pt = PAPER_APPENDIX[r["name"]]
        lines.append(
            f"| {r['name']} | {r['traj_delta_rad']:.2f} | {r['traj_len_m']:.2f} | "
            f"{r['dur_s']:.2f} | {r['plan_time_s']:.2f} | {pd:.2f} | {pt:.2f} |"
        )
    atomic_write(Path(out).with_suffix(".md"), markdown(doc) + "\n".join(lines) + "\n")
    return 0


def main(argv=None) -> int:
    from twin.files import atomic_write
    from twin.task import SUITE_DIR, TaskError

    ap = argparse.ArgumentParser(prog="python -m benchmarks.ablation", description=__doc__)
    ap.add_argument("--suite", default=str(SUITE_DIR))
    ap.add_argument("--quick", action="store_true", help="4 tasks per tier")
    ap.add_argument("--ks", type=int, nargs="+", default=list(range(1, 11)))
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--pairs", type=int, default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="results/k_ablation")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument(
        "--appendix",
        action="store_true",
        help="the IK comparison instead: full (SubnetIK), full:ik=analytic_fd, noebm "
        "-> results/appendix_ik.*",
    )
    args = ap.parse_args(argv)
    try:
        tasks = suite_tasks(args.suite, args.quick)
    except (TaskError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    cmd = " ".join(["python -m benchmarks.ablation", *(sys.argv[1:] if argv is None else argv)])
    if args.appendix:
        return appendix(tasks, args, cmd)
    doc = sweep(tasks, [f"full:k={k}" for k in args.ks], list(range(args.seeds)), args.out,
                args.workers, pairs=args.pairs, progress=not args.no_progress,
                command=cmd)  # fmt: skip
    png = atomic_write(Path(args.out).with_suffix(".png"), plot(doc))
    print(f"[ablation] wrote {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
