"""`make grasp-bench`: the grasp prior on held-out instances -> results/grasp_bench.{json,md}.

Per held-out object: sample 200 grasps and score them (timed, one torch thread); physics
check (grasp.physics) of the top-50 by confidence and of 50 random others; coverage of the
object's geometric positives by the 200 samples (2 cm at the TCP, 20 deg; also reported with
the translation at the grasp-frame origin); discriminator AUROC against
the geometric labels of the held-out labelled set plus the samples, and against physics on
the physics-checked samples.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

from benchmarks import REPO
from planner.grasp.data import DataConfig, generate, objects
from planner.grasp.labels import GraspLabeler
from planner.grasp.metrics import auroc, coverage
from planner.grasp.objects import GraspObject, task_objects
from planner.grasp.partial import view_cloud
from planner.grasp.physics import PhysicsChecker
from planner.grasp.prior import CHECKPOINTS, Discriminator, GraspPrior
from twin.files import machine, write_results
from twin.gripper import gripper_geometry

RESULTS = REPO / "results"


def eval_object(prior, disc, obj: GraspObject, cloud, ref_T, lab_T, lab_y, n, seed, rng):
    """Metrics for one object; ref_T are its geometric positives (coverage reference)."""
    prior.sample(cloud, n, seed)  # warm-up
    t0 = time.perf_counter()
    T = prior.sample(cloud, n, seed)
    conf = disc.score(cloud, T)
    dt = time.perf_counter() - t0
    labeler = GraspLabeler(obj)
    L = labeler.label(T)
    pen, miss = labeler.penetration_miss(T)
    tcp = gripper_geometry().tcp_z
    order = np.argsort(-conf)
    top = order[:50]
    rest = rng.permutation(order[50:])[:50]
    sel = np.concatenate([top, rest])
    phys = PhysicsChecker(obj).check(T[sel], L.width_pre[sel])
    ok = np.array([r.ok for r in phys])
    out = {
        "points": len(cloud),
        "sample_200_s": dt,
        "top50_physics_precision": float(ok[: len(top)].mean()),
        "top50_geometric_precision": float(L.ok[top].mean()),
        "sample_geometric_success": float(L.ok.mean()),
        "sample_touch_rate": float((~pen & ~miss).mean()),
        "coverage": coverage(ref_T, T, at=tcp) if len(ref_T) else float("nan"),
        "coverage_origin": coverage(ref_T, T) if len(ref_T) else float("nan"),
        "phys_conf": conf[sel],
        "phys_ok": ok,
        "geo_conf": conf,
        "geo_y": L.ok,
    }
    if lab_T is not None:
        out["lab_conf"] = disc.score(cloud, lab_T)
        out["lab_y"] = lab_y
    return out


CLOUDS = ("full", "1view", "2views")  #: the clouds the prior is given (--clouds)
CLOUD_NAMES = {"full": "full surface", "1view": "1 view", "2views": "2 views",
               "cameras": "cell cameras"}  # fmt: skip


def partial(obj: GraspObject, kind: str, rng: np.random.Generator, n: int = 2048) -> np.ndarray:
    """The object's cloud as one or two table-top depth views see it (planner.grasp.partial),
    subsampled to n points like the full clouds."""
    P, N = obj.sample_surface(30000, rng)
    c = view_cloud(P, N, 1 if kind == "1view" else 2, rng)
    return c[rng.permutation(len(c))[:n]] if len(c) > n else c


def camera_cloud(task_name: str, seed: int) -> np.ndarray:
    """The object's points as the cell's two simulated cameras see it at its initial pose
    (twin.perceive_cameras: segmented, fused), in the object frame of the registered pose."""
    from twin.perceive_cameras import estimate_object_pose

    est = estimate_object_pose(task_name, seed=seed)
    T = np.linalg.inv(np.asarray(est.T_world_object, float))
    P = np.asarray(est.clouds["object"], float)
    return (P @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


def markdown(res: dict) -> str:
    lines = [
        "# grasp_bench",
        "",
        f"`{res['command']}` on {res['date']}, {res['machine']}.",
        "",
        f"Held-out instances: {res['n_objects']} (families as training, unseen seeds). "
        f"Top-50 physics precision **{res['top50_physics_precision']:.3f}** (goal >= 0.85), "
        f"coverage **{res['coverage']:.3f}** (goal >= 0.5), AUROC **{res['auroc']:.3f}** "
        f"(goal >= 0.9), sample+score 200 grasps **{res['sample_200_s']:.3f} s** "
        f"(goal <= 0.15 s).",
        "",
        f"AUROC against physics on the physics-checked samples (top-50 + 50 random others per "
        f"object, a biased subset): {res['auroc_physics']:.3f}. Geometric-label precision "
        f"against physics (training subset): {res['label_precision_physics']:.3f}.",
        "",
        f"Sampling: {res['sampling']}. Coverage: a labelled grasp is covered when a sample "
        "lies within 2 cm at the TCP (the point between the pads) and 20 deg (finger swap "
        "allowed); `coverage_origin` measures the 2 cm at the grasp-frame origin, 0.19 m behind "
        "the TCP, where 20 deg of rotation alone moves it 6.6 cm. `sample_touch_rate`: raw "
        "samples that neither penetrate nor miss the object (fast geometric check).",
        "",
        "| name | n | top50_physics_precision | top50_geometric_precision | "
        "sample_geometric_success | sample_touch_rate | coverage | coverage_origin | auroc | "
        "sample_200_s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    partial_rows = [r for r in res["rows"] if r.get("cloud", "full") != "full"]
    for r in [r for r in res["rows"] if r.get("cloud", "full") == "full"]:
        lines.append(
            f"| {r['name']} | {r['n']} | {r['top50_physics_precision']:.3f} | "
            f"{r['top50_geometric_precision']:.3f} | {r['sample_geometric_success']:.3f} | "
            f"{r['sample_touch_rate']:.3f} | {r['coverage']:.3f} | {r['coverage_origin']:.3f} | "
            f"{r['auroc']:.3f} | {r['sample_200_s']:.3f} |"
        )
    if partial_rows:
        lines += ["", *_partial_markdown(res, partial_rows)]
    return "\n".join(lines) + "\n"


def _partial_markdown(res: dict, rows: list[dict]) -> list[str]:
    full = {r["name"]: r for r in res["rows"] if r.get("cloud", "full") == "full"}
    keys = ("top50_physics_precision", "top50_geometric_precision", "sample_geometric_success",
            "coverage", "auroc")  # fmt: skip
    out = [
        "## Partial clouds",
        "",
        "The same objects, samples and checks (physics and labels on the whole object), the "
        "prior and the discriminator given only what depth cameras see (planner.grasp.partial): "
        "`1 view`, one camera 0.85 m away at 20-60 deg elevation; `2 views`, a second one "
        "opposite; D435 axial noise; never the face the object stands on. `cell cameras`: the "
        "built-in tasks' objects as the cell's two simulated cameras see them "
        "(twin.perceive_cameras: segmented, fused, in the registered object frame). In brackets: "
        "the same figure with the full cloud.",
        "",
        "| objects | cloud | n | points | " + " | ".join(keys) + " |",
        "|---|---|---|---|" + "---|" * len(keys),
    ]
    for r in rows:
        ref = full.get(r["name"], {})
        cells = [
            f"{r[k]:.3f} ({ref[k]:.3f})" if k in ref and np.isfinite(ref[k]) else f"{r[k]:.3f}"
            for k in keys
        ]
        head = f"| {r['name']} | {CLOUD_NAMES[r['cloud']]} | {r['n']} | {r['points']:.0f} | "
        out.append(head + " | ".join(cells) + " |")
    return out


def _agg(name: str, items: list[dict], cloud: str = "full") -> dict:
    def cat(k):
        return np.concatenate([it[k] for it in items if k in it])

    y = np.concatenate([cat("lab_y"), cat("geo_y")]) if any("lab_y" in i for i in items) else None
    s = np.concatenate([cat("lab_conf"), cat("geo_conf")]) if y is not None else None
    return {
        "name": name,
        "cloud": cloud,
        "points": float(np.median([i["points"] for i in items])),
        "n": len(items),
        "top50_physics_precision": float(np.mean([i["top50_physics_precision"] for i in items])),
        "top50_geometric_precision": float(
            np.mean([i["top50_geometric_precision"] for i in items])
        ),
        "sample_geometric_success": float(np.mean([i["sample_geometric_success"] for i in items])),
        "sample_touch_rate": float(np.mean([i["sample_touch_rate"] for i in items])),
        "coverage": float(np.nanmean([i["coverage"] for i in items])),
        "coverage_origin": float(np.nanmean([i["coverage_origin"] for i in items])),
        "auroc": auroc(s, y) if y is not None else auroc(cat("geo_conf"), cat("geo_y")),
        "auroc_physics": auroc(cat("phys_conf"), cat("phys_ok")),
        "sample_200_s": float(np.median([i["sample_200_s"] for i in items])),
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n-objects", type=int, default=30, help="held-out instances (>= 20)")
    ap.add_argument("--n", type=int, default=200, help="grasps sampled per object")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tasks", default="cup,t_brick,bridge_brick", help="'' to skip")
    ap.add_argument("--out", type=Path, default=RESULTS / "grasp_bench")
    ap.add_argument("--checkpoints", type=Path, default=CHECKPOINTS, help="checkpoint folder")
    ap.add_argument(
        "--clouds",
        default=",".join(CLOUDS),
        help=f"clouds given to the prior, of {', '.join(CLOUDS)}; the tasks' objects are also "
        "given the cell cameras' cloud unless only 'full' is named",
    )
    args = ap.parse_args(argv)
    clouds = [c for c in args.clouds.split(",") if c]
    if "full" not in clouds or not set(clouds) <= set(CLOUDS):
        ap.error(f"--clouds: 'full' and any of {', '.join(CLOUDS[1:])}, got '{args.clouds}'")
    torch.set_num_threads(1)
    t0 = time.time()
    ck = args.checkpoints
    prior = GraspPrior.load(ck / "grasp_prior.pt")
    disc = Discriminator.load(ck / "grasp_discriminator.pt")
    meta = torch.load(ck / "grasp_prior.pt", weights_only=False)["meta"]
    dcfg = DataConfig(**meta["data"])
    data = generate(dcfg, log=lambda m: print(m, flush=True))
    _, test_objs = objects(dcfg)
    rng = np.random.default_rng(args.seed)
    per = []
    for k, (rec, obj) in enumerate(list(zip(data["test"], test_objs))[: args.n_objects]):
        ref = rec["T"][rec["y"] & (rec["kind"] == 0)]
        r = eval_object(
            prior, disc, obj, rec["cloud"], ref, rec["T"], rec["y"], args.n, args.seed + k, rng
        )
        r["family"] = rec["family"]
        per.append(r)
        print(
            f"[{time.time() - t0:6.0f} s] {obj.name}: top50 phys {r['top50_physics_precision']:.2f}"
            f" geo {r['top50_geometric_precision']:.2f} cov {r['coverage']:.2f}"
            f" t {r['sample_200_s']:.3f} s",
            flush=True,
        )
    rows = [_agg("held_out_all", per)]
    for fam in sorted({p["family"] for p in per}):
        rows.append(_agg(fam, [p for p in per if p["family"] == fam]))
    tasks = task_objects([t for t in args.tasks.split(",") if t])
    for name, obj, cloud in tasks:
        r = eval_object(prior, disc, obj, cloud, np.zeros((0, 4, 4)), None, None, args.n, 0, rng)
        rows.append(_agg(f"task_{name}", [r]))
        print(f"task {name}: top50 phys {r['top50_physics_precision']:.2f}", flush=True)
    allr = rows[0]
    for ci, kind in enumerate(c for c in clouds if c != "full"):  # the same objects, seen
        crng = np.random.default_rng([args.seed, ci + 1])
        part = []
        for k, (rec, obj) in enumerate(list(zip(data["test"], test_objs))[: args.n_objects]):
            ref = rec["T"][rec["y"] & (rec["kind"] == 0)]
            cloud = partial(obj, kind, crng)
            r = eval_object(prior, disc, obj, cloud, ref, rec["T"], rec["y"], args.n,
                            args.seed + k, crng)  # fmt: skip
            r["family"] = rec["family"]
            part.append(r)
            print(
                f"[{time.time() - t0:6.0f} s] {obj.name} ({kind}, {len(cloud)} points): top50 "
                f"phys {r['top50_physics_precision']:.2f} cov {r['coverage']:.2f}",
                flush=True,
            )
        rows.append(_agg("held_out_all", part, kind))
        for fam in sorted({p["family"] for p in part}):
            rows.append(_agg(fam, [p for p in part if p["family"] == fam], kind))
    if len(clouds) > 1:  # the tasks' objects as the cell's cameras see them
        crng = np.random.default_rng([args.seed, 99])
        for name, obj, _ in tasks:
            cloud = camera_cloud(name, args.seed)
            r = eval_object(prior, disc, obj, cloud, np.zeros((0, 4, 4)), None, None, args.n,
                            0, crng)  # fmt: skip
            rows.append(_agg(f"task_{name}", [r], "cameras"))
            print(f"task {name} (cameras, {len(cloud)} points): top50 phys "
                  f"{r['top50_physics_precision']:.2f}", flush=True)  # fmt: skip
    res = {
        "command": "python -m benchmarks.grasp " + " ".join(sys.argv[1:]),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(f"torch threads {torch.get_num_threads()}"),
        "git": subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
        ).stdout.strip(),
        "n_objects": len(per),
        "top50_physics_precision": allr["top50_physics_precision"],
        "coverage": allr["coverage"],
        "coverage_origin": allr["coverage_origin"],
        "sampling": f"noise_scale {prior.noise_scale}, refine_steps {prior.refine_steps}, "
        f"T = {prior.scheduler.T}",
        "auroc": allr["auroc"],
        "auroc_physics": allr["auroc_physics"],
        "sample_200_s": allr["sample_200_s"],
        "label_precision_physics": meta["label_precision"]["precision"],
        "goals": {
            "top50_physics_precision": 0.85,
            "coverage": 0.5,
            "auroc": 0.9,
            "sample_200_s": 0.15,
        },
        "clouds": clouds,
        "rows": rows,
        "wall_s": round(time.time() - t0, 1),
    }
    write_results(args.out, res, markdown(res))
    print(f"wrote {args.out}.json/.md in {res['wall_s']} s")


if __name__ == "__main__":
    main()
