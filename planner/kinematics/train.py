"""Train SubnetIK from analytic IK (`make train-ik`): seeded, wall-clock budgeted, CPU.

python -m planner.kinematics.train [--minutes 25] [--seed 0] [--out PATH]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from planner.kinematics import data
from planner.kinematics.evaluate import oracle_metrics
from planner.kinematics.fk import fk_dh_torch
from planner.kinematics.losses import subnet_loss
from planner.kinematics.network import SubnetConfig, SubnetMLP
from planner.kinematics.pose import pose9d
from planner.kinematics.subnetik import DEFAULT_CHECKPOINT, SubnetIK
from twin.files import atomic_save_torch, machine


class Pool:
    """Labelled samples (reachable pool refreshed every step, fixed unreachable pool)."""

    def __init__(self, s: data.IKSamples):
        self.T, self.theta, self.ok, self.reach = s.T, s.theta, s.ok, s.reach

    def replace(self, idx: np.ndarray, s: data.IKSamples) -> None:
        self.T[idx], self.theta[idx], self.ok[idx], self.reach[idx] = s.T, s.theta, s.ok, s.reach


def fresh_reachable(rng, n: int) -> data.IKSamples:
    return data.label(data.reachable_poses(rng, n), data.random_joints(rng, n))


def make_batch(rng, reach: Pool, n_r: int, unreach: Pool, n_u: int):
    """Torch float32 batch: n_r samples of the reachable pool, n_u of the unreachable pool.

    Targets T_t (B, 8, 4, 4) are the FK of the branch targets (the query pose itself for
    exact branches, the closest reachable pose otherwise). q_cur is drawn fresh.
    """
    ir = rng.integers(0, len(reach.T), size=n_r)
    iu = rng.integers(0, len(unreach.T), size=n_u)
    cat = lambda a, b: torch.as_tensor(np.concatenate([a[ir], b[iu]]))  # noqa: E731
    T = cat(reach.T, unreach.T).float()
    theta = cat(reach.theta, unreach.theta)
    with torch.no_grad():
        T_t = fk_dh_torch(theta).float()
    q_cur = torch.as_tensor(data.random_joints(rng, n_r + n_u), dtype=torch.float32)
    return T, q_cur, theta.float(), T_t, cat(reach.ok, unreach.ok), cat(reach.reach, unreach.reach)


def save(net: SubnetMLP, path: Path, meta: dict) -> None:
    state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    atomic_save_torch(path, {"config": net.cfg.to_dict(), "state_dict": state, "meta": meta})


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--minutes", type=float, default=27.0, help="wall budget incl. data [min]")
    ap.add_argument(
        "--steps", type=int, default=0, help="train exactly this many steps (0: budget)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--unreach-frac", type=float, default=0.2)
    ap.add_argument("--unreach-pool", type=int, default=40000)
    ap.add_argument("--reach-pool", type=int, default=150000)
    ap.add_argument("--refresh", type=int, default=256, help="reachable samples renewed per step")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--width", type=int, default=512)
    ap.add_argument("--depth", type=int, default=4, help="backbone hidden layers")
    ap.add_argument("--angle-loss", choices=["l1", "l2"], default="l1")
    ap.add_argument("--sub-width", type=int, default=128)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=DEFAULT_CHECKPOINT)
    return ap


def _step(args, net, opt, rng, reach, unreach, n_r, n_u, frac):
    """One optimiser step at progress frac (cosine learning rate) -> (lr, loss terms)."""
    lr = args.lr * (0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * min(frac, 1.0))))
    for g in opt.param_groups:
        g["lr"] = lr
    if args.refresh:
        reach.replace(
            rng.integers(0, len(reach.T), args.refresh), fresh_reachable(rng, args.refresh)
        )
    T, q_cur, theta, T_t, ok, rch = make_batch(rng, reach, n_r, unreach, n_u)
    cs, vl, rl = net(pose9d(T), q_cur)
    terms = subnet_loss(cs, vl, rl, theta, T_t, ok, rch, angle=args.angle_loss)
    opt.zero_grad(set_to_none=True)
    terms.total.backward()
    torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
    opt.step()
    return lr, terms


def _final_meta(args, net, step, n_params, wall, m) -> dict:
    return {
        "seed": args.seed,
        "steps": step,
        "batch": args.batch,
        "unreach_frac": args.unreach_frac,
        "unreach_pool": args.unreach_pool,
        "reach_pool": args.reach_pool,
        "refresh": args.refresh,
        "n_params": n_params,
        "wall_s": wall,
        "threads": args.threads,
        "lr": args.lr,
        "angle_loss": args.angle_loss,
        "config": net.cfg.to_dict(),
        "command": " ".join(["python -m planner.kinematics.train"] + sys.argv[1:]),
        "machine": machine(f"torch threads {torch.get_num_threads()}"),
        "eval_1000_reachable": m,
        "torch": str(torch.__version__),
    }


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    print(
        f"[train-ik] seed {args.seed}, budget {args.minutes} min, building unreachable pool "
        f"({args.unreach_pool} poses)",
        flush=True,
    )
    U = data.unreachable_poses(rng, args.unreach_pool)
    unreach = Pool(data.label(U, data.random_joints(rng, len(U))))
    reach = Pool(fresh_reachable(rng, args.reach_pool))
    print(f"[train-ik] pools ready in {time.time() - t0:.0f} s", flush=True)

    net = SubnetMLP(SubnetConfig(width=args.width, depth=args.depth, sub_width=args.sub_width))
    n_params = sum(p.numel() for p in net.parameters())
    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=1e-6)
    n_u = int(round(args.batch * args.unreach_frac))
    n_r = args.batch - n_u
    budget = args.minutes * 60.0
    step, last_save, last_print = 0, time.time(), 0.0
    eval_rng = np.random.default_rng(12345)
    T_eval = data.reachable_poses(eval_rng, 1000)
    q_eval = data.random_joints(eval_rng, 1000)
    while True:
        frac = step / args.steps if args.steps else (time.time() - t0) / budget
        if frac >= 1.0:
            break
        lr, terms = _step(args, net, opt, rng, reach, unreach, n_r, n_u, frac)
        step += 1
        now = time.time()
        if now - last_print > 30:
            last_print = now
            print(
                f"[train-ik] {now - t0:6.0f} s step {step:6d} lr {lr:.2e} loss "
                f"{terms.total.item():.4f} angle {terms.angle.item():.2e} fk "
                f"{terms.fk.item():.3f} bce {terms.bce.item():.3f}",
                flush=True,
            )
        if now - last_save > 300:
            last_save = now
            m = oracle_metrics(SubnetIK(net), T_eval, q_eval)
            net.train()
            meta = {"seed": args.seed, "steps": step, "wall_s": now - t0, "partial": True}
            save(net, args.out, meta)
            print(f"[train-ik] checkpoint at step {step}: {m}", flush=True)
    wall = time.time() - t0
    m = oracle_metrics(SubnetIK(net), T_eval, q_eval)
    save(net, args.out, _final_meta(args, net, step, n_params, wall, m))
    size = args.out.stat().st_size / 1e6
    print(
        f"[train-ik] done: {step} steps in {wall:.0f} s, {n_params} params, {size:.2f} MB "
        f"-> {args.out}\n[train-ik] reachable eval: {m}",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
