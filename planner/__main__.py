"""Planner command line (argument parsing and printing only; the work is planner.api).

    python -m planner select TASK [--mode scene] [--k 3] [--mcmc 5] [--pairs 200] [--seed 0]
                                  [--out sel.json] [--rrd out.rrd]
    python -m planner plan TASK [same options] -o plan.json

Exit codes: 0 ok, 2 bad input (task file, options), 3 motion generation failed,
4 no feasible tuple (the message gives the candidates lost per filter).
"""

from __future__ import annotations

import argparse
import sys

from planner.api import CONFIGS, EXIT_INFEASIBLE
from planner.strategies import add_plan_options

EXIT_BAD_INPUT = 2


def _add_selection_args(p: argparse.ArgumentParser, modes=CONFIGS) -> None:
    p.add_argument("task", help="built-in task (cup, t_brick, bridge_brick) or a task file")
    p.add_argument(
        "--mode",
        default="scene",
        choices=modes,
        help="scene: the scene-aware selection (default); full, ho, noebm, nomcmc: the method",
    )
    p.add_argument("--k", type=int, default=3, help="guided denoising steps")
    p.add_argument("--mcmc", type=int, default=5, help="MCMC refinements per guided step")
    p.add_argument("--pairs", type=int, default=200, help="tuples optimised together (N)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--threads", type=int, default=1, help="torch threads (1: fastest on 2 shared cores)"
    )
    p.add_argument("--rrd", default=None, help="write a Rerun recording of the selection")
    add_plan_options(p)
    p.add_argument(
        "--attempts",
        type=int,
        default=None,
        help="seeds tried when no tuple is feasible or plannable (default: 4; 1 for scene, "
        "which samples further batches itself)",
    )


def plan_config(args):
    from planner.api import PlanConfig
    from planner.handoff import MotionConfig

    return PlanConfig(
        mode=args.mode,
        k=args.k,
        mcmc=args.mcmc,
        pairs=args.pairs,
        seed=args.seed,
        attempts=None if args.attempts is None else max(1, args.attempts),
        threads=args.threads,
        strategy=args.strategy,
        perception=getattr(args, "perception", "truth"),
        depth_files=getattr(args, "depth_files", None),
        motion=MotionConfig.for_profile(getattr(args, "profile", "default")),
    )


def _print(msg: str) -> None:
    print(msg, flush=True)


def _write_rrd(path, trace: dict | None, sel) -> None:
    from planner.recording import write_selection_rrd

    write_selection_rrd(path, trace, sel)


def cmd_select(args) -> int:
    from planner.api import select

    sel, trace, _ = select(args.task, plan_config(args), log=_print)
    if args.rrd:
        _write_rrd(args.rrd, trace, sel)
    if args.out:
        print(f"wrote {sel.save(args.out)}")
    return 0 if sel.feasible else EXIT_INFEASIBLE


def cmd_plan(args) -> int:
    from planner.api import plan

    res = plan(args.task, plan_config(args), log=_print)
    if args.rrd:
        _write_rrd(args.rrd, res.trace, res.selection)
    if not res.ok:
        print(f"error: {res.reason}", file=sys.stderr)
        return res.exit_code
    print(res.summary(), flush=True)
    print(f"wrote {res.write(args.out)}")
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
    except (TaskError, CellConfigError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
