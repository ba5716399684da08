"""`make train-grasp`: generate the data set, train the diffusion prior, then the discriminator.

    python -m planner.grasp.train [--gen-iters 30000] [--disc-iters 5000] [--seed 0]

Stages: data (objects, labels, physics re-check; cached), generator, sampling defaults
(tune_sampling on validation training objects), on-generator samples, discriminator.
The discriminator is trained on geometric positives, antipodal negatives, perturbed
positives (hard negatives) and the trained generator's own samples labelled by the
geometric check (on-generator training). Seeded; torch uses one thread.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from twin.files import atomic_write
from twin.gripper import gripper_geometry

from . import representation as rep
from .data import DataConfig, generate, label_precision, objects
from .labels import GraspLabeler
from .networks import GraspDiscriminatorNet, NetConfig, NoisePredictor
from .objects import FAMILIES
from .prior import CHECKPOINTS, POINT_SCALE, Discriminator, GraspPrior
from .scheduler import DDPMScheduler


def yaw_matrix(a: np.ndarray) -> np.ndarray:
    """(O,) angles -> (O, 4, 4) rotations about z."""
    c, s = np.cos(a), np.sin(a)
    M = np.tile(np.eye(4), (len(a), 1, 1))
    M[:, 0, 0], M[:, 0, 1], M[:, 1, 0], M[:, 1, 1] = c, -s, s, c
    return M


class Batcher:
    """Random batches of (cloud, grasps) with yaw and finger-swap augmentation."""

    def __init__(self, records: list[dict], rng: np.random.Generator):
        self.recs = records
        self.rng = rng
        self.centers = [r["cloud"].mean(0) for r in records]

    def clouds(self, idx: np.ndarray, n: int, yaw: np.ndarray) -> np.ndarray:
        """(O, n, 3) centred, yawed clouds [m] with 1 mm noise."""
        out = []
        for j, i in enumerate(idx):
            r = self.recs[i]
            p = r["cloud"][self.rng.choice(len(r["cloud"]), n, replace=False)] - self.centers[i]
            out.append(p @ yaw[j, :3, :3].T + self.rng.normal(scale=0.001, size=p.shape))
        return np.stack(out).astype(np.float32)

    def grasps(self, i: int, sel: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """(B, 4, 4) grasps relative to the cloud centre, yawed, random finger swap."""
        T = self.recs[i]["T"][sel].astype(np.float64).copy()
        T[:, :3, 3] -= self.centers[i]
        T = yaw[None] @ T
        flip = self.rng.uniform(size=len(T)) < 0.5
        T[flip] = T[flip] @ np.diag([-1.0, -1.0, 1.0, 1.0])
        return T


def train_generator(data, cfg: NetConfig, args, log) -> tuple[NoisePredictor, float, list]:
    rng = np.random.default_rng(args.seed)
    torch.manual_seed(args.seed)
    recs = [r for r in data["train"] if r["y"].sum() >= 8]
    bat = Batcher(recs, rng)
    pos = [np.flatnonzero(r["y"]) for r in recs]
    off = args.tcp_offset
    allT = np.concatenate(
        [
            r["T"][p][:, :3, 3] + off * r["T"][p][:, :3, 2] - c
            for r, p, c in zip(recs, pos, bat.centers)
        ]
    )
    t_scale = float(np.sqrt((allT**2).sum(1).mean()))
    sch = DDPMScheduler.cosine(args.steps)
    net = NoisePredictor(cfg, args.steps)
    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, args.lr, total_steps=args.gen_iters)
    O, B = args.objects_per_batch, args.grasps_per_object
    losses, t0 = [], time.time()
    for it in range(args.gen_iters):
        idx = rng.choice(len(recs), O, replace=len(recs) < O)
        yaw = yaw_matrix(rng.uniform(0, 2 * np.pi, O))
        P = torch.from_numpy(bat.clouds(idx, cfg.n_points, yaw)) / POINT_SCALE
        T = np.stack([bat.grasps(i, rng.choice(pos[i], B), yaw[j]) for j, i in enumerate(idx)])
        x0 = rep.from_pose(torch.from_numpy(T).float(), t_scale, None, off)
        t = torch.randint(1, args.steps + 1, (O, B))
        e = torch.randn_like(x0)
        pred = net(sch.q_sample(x0, t, e), t, net.encode(P))
        loss = ((pred - e) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if (it + 1) % args.log_every == 0 or it == 0:
            log(
                f"gen {it + 1}/{args.gen_iters} loss {np.mean(losses[-args.log_every :]):.4f} "
                f"{time.time() - t0:.0f} s"
            )
    return net.eval(), t_scale, losses


def on_generator_samples(prior: GraspPrior, data, objs, n: int, log) -> None:
    """Add the generator's own samples (geometric labels, kind 2) to each training record."""
    t0 = time.time()
    for k, (r, obj) in enumerate(zip(data["train"], objs)):
        T = prior.sample(r["cloud"], n, seed=k)
        L = GraspLabeler(obj).label(T)
        r["T_gen"], r["y_gen"] = T.astype(np.float32), L.ok
        if (k + 1) % 40 == 0:
            acc = np.mean([x["y_gen"].mean() for x in data["train"][: k + 1]])
            el = time.time() - t0
            log(f"on-generator: {k + 1} objects, geometric success {acc:.2f}, {el:.0f} s")


SAMPLING_GRID = tuple((ns, k) for ns in (0.5, 0.7, 1.0) for k in (0, 3, 6, 10))


def tune_sampling(
    prior: GraspPrior, recs, objs, min_touch: float, log, grid=SAMPLING_GRID, n: int = 200
) -> tuple[tuple[float, int], list[dict]]:
    """Pick (noise_scale, refine_steps) on validation objects (every 24th training object):
    the largest coverage (2 cm at the TCP, 20 deg) among the settings whose samples neither
    penetrate nor miss at >= min_touch; the largest such rate if none reaches it.

    The floor (default 0.97) is high because the validation objects were trained on: unseen
    objects run 5-10 points lower (model card), and the built-in task objects must stay
    >= 0.8."""
    from .metrics import coverage

    tcp = gripper_geometry().tcp_z
    val = list(range(0, len(recs), 24))[:10]
    # per object, once: its labeller (it builds a MuJoCo check scene) and reference positives
    labs = {j: GraspLabeler(objs[j]) for j in val}
    refs = {j: recs[j]["T"][recs[j]["y"] & (recs[j]["kind"] == 0)] for j in val}
    rows = []
    for ns, k in grid:
        cov, touch = [], []
        for j in val:
            T = prior.sample(recs[j]["cloud"], n, seed=j, noise_scale=ns, refine_steps=k)
            cov.append(coverage(refs[j], T, at=tcp))
            pen, miss = labs[j].penetration_miss(T)
            touch.append(float((~pen & ~miss).mean()))
        rows.append({"noise_scale": ns, "refine_steps": k, "coverage": float(np.mean(cov)),
                     "touch": float(np.mean(touch))})  # fmt: skip
        log(f"sampling noise {ns} refine {k}: coverage {rows[-1]['coverage']:.3f} "
            f"touch {rows[-1]['touch']:.3f}")  # fmt: skip
    ok = [r for r in rows if r["touch"] >= min_touch]
    best = max(ok, key=lambda r: r["coverage"]) if ok else max(rows, key=lambda r: r["touch"])
    return (best["noise_scale"], best["refine_steps"]), rows


def disc_pools(r: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """(T, y) pools: positives, antipodal negatives, perturbed, generator samples."""
    y, kind = r["y"], r["kind"]
    pools = [
        (r["T"][y & (kind == 0)], np.ones(int((y & (kind == 0)).sum()), bool)),
        (r["T"][~y & (kind == 0)], np.zeros(int((~y & (kind == 0)).sum()), bool)),
        (r["T"][kind == 1], y[kind == 1]),
    ]
    if "T_gen" in r:
        pools.append((r["T_gen"], r["y_gen"]))
    return pools


def train_discriminator(data, cfg: NetConfig, args, log) -> tuple[GraspDiscriminatorNet, list]:
    rng = np.random.default_rng(args.seed + 1)
    torch.manual_seed(args.seed + 1)
    recs = data["train"]
    pools = [disc_pools(r) for r in recs]
    weights = np.array([0.3, 0.2, 0.25, 0.25])
    net = GraspDiscriminatorNet(cfg)
    if args.disc_init is not None:
        net.load_state_dict(Discriminator.load(args.disc_init).net.state_dict())
        log(f"discriminator: warm start from {args.disc_init}")
    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, args.lr, total_steps=args.disc_iters)
    O, B = args.disc_objects, args.disc_grasps
    losses, t0 = [], time.time()
    bce = torch.nn.BCEWithLogitsLoss()
    for it in range(args.disc_iters):
        idx = rng.choice(len(recs), O, replace=len(recs) < O)
        Ps, ys = [], []
        for i in idx:
            r = recs[i]
            P = r["cloud"][rng.choice(len(r["cloud"]), cfg.disc_points, replace=False)]
            ok = [len(p[0]) > 0 for p in pools[i]]
            w = weights[: len(ok)] * np.array(ok)
            which = rng.choice(len(w), B, p=w / w.sum())
            Tb, yb = [], []
            for k in range(len(w)):
                m = int((which == k).sum())
                if m:
                    j = rng.integers(len(pools[i][k][0]), size=m)
                    Tb.append(pools[i][k][0][j])
                    yb.append(pools[i][k][1][j])
            T = np.concatenate(Tb).astype(np.float64)
            flip = rng.uniform(size=len(T)) < 0.5
            T[flip] = T[flip] @ np.diag([-1.0, -1.0, 1.0, 1.0])
            P = P + rng.normal(scale=0.001, size=P.shape)
            Pg = np.einsum("bji,bnj->bni", T[:, :3, :3], P[None] - T[:, None, :3, 3])
            Ps.append(Pg)
            ys.append(np.concatenate(yb))
        Pg = torch.from_numpy(np.stack(Ps)).float()
        y = torch.from_numpy(np.stack(ys)).float()
        loss = bce(net(Pg), y)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if (it + 1) % args.log_every == 0 or it == 0:
            log(
                f"disc {it + 1}/{args.disc_iters} bce {np.mean(losses[-args.log_every :]):.4f} "
                f"{time.time() - t0:.0f} s"
            )
    return net.eval(), losses


def parse(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-train", type=int, default=DataConfig.n_train)
    ap.add_argument("--n-test", type=int, default=DataConfig.n_test)
    ap.add_argument("--steps", type=int, default=10, help="diffusion steps T")
    ap.add_argument("--n-keys", type=int, default=NetConfig.n_keys, help="attended points")
    ap.add_argument("--gen-iters", type=int, default=30000)
    ap.add_argument("--disc-iters", type=int, default=5000)
    ap.add_argument("--objects-per-batch", type=int, default=16)
    ap.add_argument("--grasps-per-object", type=int, default=32)
    ap.add_argument("--disc-grasps", type=int, default=32)
    ap.add_argument("--disc-objects", type=int, default=8)
    ap.add_argument("--gen-samples", type=int, default=128, help="on-generator samples/object")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument(
        "--tcp-offset", type=float, default=gripper_geometry().tcp_z, help="[m] see representation"
    )
    ap.add_argument(
        "--sampling",
        default="auto",
        help="default noise_scale,refine_steps of sample(), e.g. 0.7,6; 'auto': tune_sampling",
    )
    ap.add_argument("--min-touch", type=float, default=0.97, help="auto sampling: touch-rate floor")
    ap.add_argument("--workers", type=int, default=2, help="data generation processes")
    ap.add_argument("--log-every", type=int, default=200)
    ap.add_argument("--out", type=Path, default=CHECKPOINTS)
    ap.add_argument("--prior", type=Path, default=None, help="reuse this generator checkpoint")
    ap.add_argument("--disc-init", type=Path, default=None, help="warm-start discriminator")
    return ap.parse_args(argv)


def main(argv=None) -> None:
    args = parse(argv)
    torch.set_num_threads(1)
    t0 = time.time()

    def log(msg: str) -> None:
        print(f"[{time.time() - t0:7.1f} s] {msg}", flush=True)

    dcfg = DataConfig(n_train=args.n_train, n_test=args.n_test, seed=args.seed)
    data = generate(dcfg, workers=args.workers, log=log)
    prec = label_precision(data)
    log(f"label precision vs physics: {prec}")
    t_data = time.time() - t0
    cfg = NetConfig(n_keys=args.n_keys)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.prior is not None:
        prior, gl = GraspPrior.load(args.prior), [float("nan")] * 200
        log(f"generator: loaded {args.prior}")
    else:
        net, t_scale, gl = train_generator(data, cfg, args, log)
        prior = GraspPrior(net, t_scale, args.tcp_offset)
        prior.save(args.out / "grasp_prior.pt", stage="generator only")
    t_gen = time.time() - t0 - t_data
    train_objs = objects(dcfg)[0]
    # sampling defaults of the checkpoint, also what the on-generator samples are drawn with
    tuning = []
    if args.sampling == "auto":
        (ns, k), tuning = tune_sampling(prior, data["train"], train_objs, args.min_touch, log)
    else:
        ns, k = float(args.sampling.split(",")[0]), int(args.sampling.split(",")[1])
    prior.noise_scale, prior.refine_steps = ns, k
    log(f"sampling defaults: noise_scale {ns}, refine_steps {k}")
    on_generator_samples(prior, data, train_objs, args.gen_samples, log)
    dnet, dl = train_discriminator(data, cfg, args, log)
    wall = time.time() - t0
    meta = {
        "command": "python -m planner.grasp.train "
        + " ".join(
            f"--{k.replace('_', '-')} {v}"
            for k, v in vars(args).items()
            if k not in ("out", "prior", "disc_init") and v is not None
        ),
        "seed": args.seed,
        "data": dcfg.__dict__,
        "families": FAMILIES,
        "n_train_positives": int(sum(r["y"].sum() for r in data["train"])),
        "label_precision": prec,
        "on_generator_geometric_success": float(
            np.mean([r["y_gen"].mean() for r in data["train"]])
        ),
        "data_gen_s": round(data.get("gen_s", t_data), 1),
        "gen_train_s": round(t_gen, 1),
        "wall_s": round(wall, 1),
        "gen_loss_first_last": [float(np.mean(gl[:100])), float(np.mean(gl[-200:]))],
        "disc_bce_first_last": [float(np.mean(dl[:100])), float(np.mean(dl[-200:]))],
        "t_scale_m": prior.t_scale,
        "sampling": {"noise_scale": prior.noise_scale, "refine_steps": prior.refine_steps},
        "sampling_tuning": tuning,
    }
    prior.save(args.out / "grasp_prior.pt", **meta)
    Discriminator(dnet, cfg.disc_points).save(cfg, args.out / "grasp_discriminator.pt", **meta)
    atomic_write(args.out / "train_meta.json", json.dumps(meta, indent=2) + "\n")
    log(f"saved checkpoints to {args.out} (wall {wall / 60:.1f} min)")


if __name__ == "__main__":
    main()
