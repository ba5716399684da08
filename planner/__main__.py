"""Planner command line.

    python -m planner select TASK [--mode full] [--k 3] [--mcmc 5] [--pairs 200] [--seed 0]
                                  [--out sel.json] [--rrd out.rrd]
    python -m planner plan TASK [same options] -o plan.json

Exit codes: 0 ok, 2 bad input (task file, options), 3 motion generation failed,
4 no feasible tuple (the message gives the candidates lost per filter).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

EXIT_BAD_INPUT, EXIT_MOTION, EXIT_INFEASIBLE = 2, 3, 4


def _add_selection_args(p: argparse.ArgumentParser) -> None:
    from planner.selection.sampler import MODES

    p.add_argument("task", help="built-in task (cup, t_brick, bridge_brick) or a task file")
    p.add_argument("--mode", default="full", choices=MODES)
    p.add_argument("--k", type=int, default=3, help="guided denoising steps")
    p.add_argument("--mcmc", type=int, default=5, help="MCMC refinements per guided step")
    p.add_argument("--pairs", type=int, default=200, help="tuples optimised together (N)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--threads", type=int, default=1, help="torch threads (1: fastest on 2 shared cores)"
    )
    p.add_argument("--rrd", default=None, help="write a Rerun recording of the selection")
    p.add_argument(
        "--attempts",
        type=int,
        default=4,
        help="retry with the next seeds when no tuple is feasible (or cannot be planned)",
    )


def _select(args):
    import torch

    from planner.recording import SelectionTrace, log_chosen, log_trace
    from planner.selection import SamplerConfig, Selector

    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = SamplerConfig(mode=args.mode, k=args.k, mcmc=args.mcmc, pairs=args.pairs, seed=args.seed)
    print(
        f"[select] {args.task}: mode {cfg.mode}, k {cfg.k}, M {cfg.mcmc}, N {cfg.pairs}, "
        f"seed {cfg.seed}",
        flush=True,
    )
    selector = getattr(args, "_selector", None) or Selector(args.task)
    args._selector = selector
    trace = SelectionTrace()
    sel = selector.select(cfg, log=trace)
    if args.rrd:
        import rerun as rr

        rec = rr.RecordingStream("bicompodiff-planner")
        rec.save(args.rrd)
        log_trace(rec, trace.arrays())
        if sel.feasible:
            log_chosen(rec, sel.key_poses)
        rec.flush()
        rec.disconnect()
    t = sel.timings
    print(
        f"[select] CF {sel.cf}/{sel.n}; sampling {t['sample_s']:.2f} s, filter "
        f"{t['filter_s']:.2f} s, total {t['total_s']:.2f} s (+ setup {t['context_s']:.2f} s)"
    )
    if sel.feasible:
        e = sel.energies
        print(
            f"[select] chosen: smooth {e['smooth']:.3f} rad, regrasp {e['regrasp']:.3f}, conf "
            f"PK {sel.confidence['pk']:.2f} PL {sel.confidence['pl']:.2f}"
        )
    else:
        print(f"[select] {sel.reason}")
    return selector, sel, trace


def _select_attempts(args):
    """Selection, retried with the next seeds (--attempts) until a tuple is feasible."""
    first = args.seed
    for i in range(max(1, args.attempts)):
        args.seed = first + i
        selector, sel, trace = _select(args)
        if sel.feasible or i + 1 == args.attempts:
            return selector, sel, trace
        print(f"[select] no feasible tuple with seed {args.seed}; trying seed {args.seed + 1}")


def cmd_select(args) -> int:
    _, sel, _ = _select_attempts(args)
    if args.out:
        print(f"wrote {sel.save(args.out)}")
    return 0 if sel.feasible else EXIT_INFEASIBLE


def cmd_plan(args) -> int:
    import numpy as np

    from planner.motion import MotionError, SequencePlanner, build_plan
    from planner.motion.sequence import KeyPoses
    from planner.plan import write_plan

    errors, first_seed, res = [], args.seed, None
    t0 = time.perf_counter()
    for attempt in range(max(1, args.attempts)):
        args.seed = first_seed + attempt
        selector, sel, trace = _select(args)
        if not sel.feasible:
            if attempt + 1 < args.attempts:
                print(f"[select] no feasible tuple with seed {args.seed}; trying the next seed")
            continue
        scene = selector.ctx.scene
        sp = SequencePlanner(scene, selector.ctx.perception.P_object)
        t0 = time.perf_counter()
        for i, kp in enumerate([sel.key_poses, *sel.alternatives]):
            key = KeyPoses(**{k: np.array(v) for k, v in kp.items()})
            try:
                res = sp.plan(key)
            except MotionError as e:
                errors.append(str(e))
                print(f"[plan] seed {args.seed} tuple {i}: {e}", file=sys.stderr)
                continue
            break
        if res is not None:
            break
    if res is None:
        if not errors:
            return EXIT_INFEASIBLE
        print(
            f"error: motion generation failed for all {len(errors)} ranked tuples; first: "
            f"{errors[0]}",
            file=sys.stderr,
        )
        return EXIT_MOTION
    motion_s = time.perf_counter() - t0
    scores = {
        "confidence": sel.confidence,
        "energies": sel.energies,
        "composite": sel.composite,
        "cf": sel.cf,
        "n": sel.n,
        "tuple_rank": i,
        "timings": sel.timings,
    }
    settings = {"mode": sel.mode, **sel.settings}
    plan = build_plan(scene, key, res, seed=sel.seed, settings=settings, scores=scores)
    plan.metrics.update(
        pk_conf=sel.confidence["pk"],
        pl_conf=sel.confidence["pl"],
        rg_cost=sel.energies["regrasp"],
        cf=sel.cf,
        plan_time_s=sel.timings["total_s"],
        motion_time_s=motion_s,
    )
    out = write_plan(plan, args.out)
    tr = Path(out).with_suffix(".trace.npz")
    np.savez_compressed(tr, **trace.arrays())
    m = plan.metrics
    print(
        f"[plan] Traj delta {m['traj_delta_rad']:.2f} rad | Traj len {m['traj_len_m']:.2f} m | "
        f"Dur {m['dur_s']:.2f} s | plan {m['plan_duration_s']:.1f} s long | motion "
        f"{motion_s:.2f} s"
    )
    print(f"wrote {out}")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m planner", description="BiCompoDiff planner")
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("select", help="choose a key-pose tuple (Algorithm 1 + filter + rank)")
    _add_selection_args(s)
    s.add_argument("--out", default=None, help="write the selection as JSON")
    s.set_defaults(fn=cmd_select)
    pl = sub.add_parser("plan", help="select, then generate the dual-arm trajectory")
    _add_selection_args(pl)
    pl.add_argument("-o", "--out", required=True, help="plan file (plan.json + plan.npz)")
    pl.set_defaults(fn=cmd_plan)
    args = p.parse_args(argv)
    from twin.cell import CellConfigError
    from twin.task import TaskError

    try:
        return args.fn(args)
    except (TaskError, CellConfigError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
