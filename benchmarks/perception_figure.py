"""The perception picture: what the cell's two depth cameras see of a task, and the pose
registered from it -> docs/perception_cloud.png (the README's and docs/perception.md's).

python -m benchmarks.perception_figure [TASK ...] [--seed 0] [--out docs/perception_cloud.png]

Per task (default: cup and suite_medium_05, an object in a corner) one row: the noisy depth
of each camera (near bright, no depth black, the segmented object in magenta), then the fused
cloud seen from above and from the side, each camera's points in its own colour, with the
object's model at the registered pose (grey outline) and at the task file's pose (green).
Seeded: the same seed draws the same picture.
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import numpy as np

from benchmarks import REPO
from twin.files import atomic_write

DEFAULT_TASKS = ("cup", str(REPO / "mjcf" / "tasks" / "suite" / "suite_medium_05.xml"))
CAMERA_COLOURS = ("tab:orange", "tab:blue", "tab:purple", "tab:brown")


def _depth_rgb(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    valid = depth > 0
    lo, hi = np.percentile(depth[valid], [1, 99]) if valid.any() else (0.0, 1.0)
    g = np.clip((hi - depth) / max(hi - lo, 1e-6), 0, 1) * 0.85 + 0.15
    rgb = np.repeat(np.where(valid, g, 0.0)[..., None], 3, axis=2)
    rgb[mask] = (1.0, 0.0, 1.0)
    return rgb


def _model_world(task, T: np.ndarray) -> np.ndarray:
    from twin.perceive_cameras import model_points

    P, _ = model_points(task, n=1500, seed=0)
    return P @ T[:3, :3].T + T[:3, 3]


def figure(tasks, seed: int = 0) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from planner.api import perception_scores
    from twin.perceive_cameras import estimate_object_pose
    from twin.task import load_task

    rows = []
    for name in tasks:
        task = load_task(name)
        est = estimate_object_pose(task, seed=seed)
        rows.append((task, est, perception_scores(task, est)))
    cams = [k for k in rows[0][1].depths]
    ncol = len(cams) + 2
    fig, axes = plt.subplots(len(rows), ncol, figsize=(4.2 * ncol, 3.4 * len(rows)),
                             squeeze=False)  # fmt: skip
    for r, (task, est, sc) in enumerate(rows):
        for c, cam in enumerate(cams):
            ax = axes[r, c]
            ax.imshow(_depth_rgb(est.depths[cam], est.masks[cam]))
            ax.set_title(f"{task.name}: {cam} ({int(est.masks[cam].sum())} object px)", fontsize=9)
            ax.axis("off")
        est_pts = _model_world(task, np.asarray(est.T_world_object))
        true_pts = _model_world(task, task.T_world_object_init)
        centre = est_pts.mean(0)
        for j, (dims, label) in enumerate((((0, 1), "from above (x, y)"),
                                           ((0, 2), "from the side (x, z)"))):  # fmt: skip
            ax = axes[r, len(cams) + j]
            ax.scatter(*(true_pts[:, dims] - centre[list(dims)]).T * 1000, s=1.5, c="tab:green",
                       alpha=0.35, label="model at the task file's pose")  # fmt: skip
            ax.scatter(*(est_pts[:, dims] - centre[list(dims)]).T * 1000, s=1.0, c="k",
                       alpha=0.2, label="model at the registered pose")  # fmt: skip
            for k, cam in enumerate(cams):
                P = np.asarray(est.clouds.get(cam, np.zeros((0, 3))))
                if len(P):
                    sub = P[:: max(1, len(P) // 1500)]
                    ax.scatter(*(sub[:, dims] - centre[list(dims)]).T * 1000, s=1.0,
                               c=CAMERA_COLOURS[k % 4], label=f"{cam}'s points")  # fmt: skip
            ax.set_aspect("equal")
            ax.set_xlabel("mm", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.set_title(f"fused cloud {label}: {sc['pos_err_mm']:.1f} mm, "
                         f"{sc['angle_err_deg']:.1f} deg", fontsize=9)  # fmt: skip
            if r == 0 and j == 1:
                ax.legend(fontsize=7, markerscale=5, loc="upper right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.perception_figure",
                                description=__doc__.splitlines()[0])  # fmt: skip
    p.add_argument("tasks", nargs="*", default=list(DEFAULT_TASKS))
    p.add_argument("--seed", type=int, default=0, help="the noise model's seed")
    p.add_argument("--out", default=str(REPO / "docs" / "perception_cloud.png"))
    args = p.parse_args(argv)
    from twin.task import TaskError, load_task

    for t in args.tasks:
        try:
            load_task(t)
        except TaskError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    png = figure(args.tasks, args.seed)
    atomic_write(Path(args.out), png)
    print(f"wrote {args.out} ({len(png) // 1024} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
