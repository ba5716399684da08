"""Executor command line.

python -m executor run plan.json [--connect ENDPOINT] [--prefix bicell] [--rrd out.rrd | --no-rrd]
    [--secure executor.yaml]
python -m executor sim TASK [--plan plan.json] [--lockstep] [--out runs/<task>-<stamp>]
    (without --plan it runs the planner first: python -m planner plan TASK ...)

Exit codes: 0 completed, 1 aborted during execution, 2 bad input (plan, task),
3 refused to start (no robot, wrong start configuration), 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import signal
import sys

from link.zenoh_cfg import DEFAULT_ENDPOINT
from planner.strategies import add_plan_options


def _add_exec_args(p) -> None:
    p.add_argument("--prefix", default="bicell", help="Zenoh key prefix (default bicell)")
    p.add_argument("--track-err", type=float, default=0.05, help="[rad] abort threshold")
    p.add_argument("--stale-ms", type=float, default=50.0, help="[ms] realtime state age limit")
    p.add_argument("--summary", default=None, help="write the run summary JSON here")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument(
        "--no-rt-priority",
        action="store_true",
        help="realtime: keep normal scheduling (default: SCHED_FIFO or nice where permitted)",
    )


def _config(args):
    from executor.run import ExecConfig

    return ExecConfig(
        track_err_max=args.track_err,
        stale_s=args.stale_ms / 1000.0,
        progress_every=0.0 if args.quiet else 2.0,
        rt_priority=not args.no_rt_priority,
    )


def _secure(args) -> int | None:
    """--secure: check the config (one line, exit 2) and use it as the session's config."""
    if getattr(args, "secure", None) is None:
        return None
    from link.secure import SecureConfigError, load_secure

    if args.zenoh_config is not None:
        print("error: --secure and --zenoh-config exclude each other", file=sys.stderr)
        return 2
    try:
        sc = load_secure(args.secure, role="executor")
    except SecureConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.prefix != sc.prefix:
        print(f"error: --prefix {args.prefix} but {sc.path} says {sc.prefix}", file=sys.stderr)
        return 2
    args.zenoh_config = str(sc.path)
    return None


def _run(args) -> int:
    from executor.session import run_plan_file

    rc = _secure(args)
    if rc is not None:
        return rc

    return run_plan_file(
        args.plan,
        connect=args.connect,
        prefix=args.prefix,
        cfg=_config(args),
        rrd=None if args.no_rrd else (args.rrd or "auto"),
        summary_path=args.summary,
        zenoh_config=args.zenoh_config,
    )


def _sim(args) -> int:
    from executor.sim import run_sim

    if (args.secure is None) != (args.secure_robot is None):
        print("error: a secure sim needs both --secure and --secure-robot", file=sys.stderr)
        return 2
    rc = _secure(args)  # before planning: a bad config is one line at once
    if rc is not None:
        return rc

    if args.plan is None:  # plan first, into the run folder
        from pathlib import Path

        from executor.sim import stamp
        from link.resources import runs_dir
        from planner.api import PlanConfig, plan
        from twin.cell import CellConfigError
        from twin.task import TaskError

        name = Path(args.task).stem
        args.out = args.out or str(runs_dir() / f"{name}-{stamp()}")
        from executor.rehearse import Rehearser
        from planner.handoff import MotionConfig

        cfg = PlanConfig(mode=args.mode, seed=args.seed, pairs=args.pairs, k=args.k,
                         mcmc=args.mcmc, strategy=args.strategy,
                         rehearse=args.rehearse, perception=args.perception,
                         depth_files=args.depth_files,
                         motion=MotionConfig.for_profile(args.profile))  # fmt: skip
        try:
            res = plan(args.task, cfg, log=lambda m: print(m, flush=True),
                       rehearse=Rehearser() if args.rehearse else None)  # fmt: skip
        except (TaskError, CellConfigError, ValueError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        if not res.ok:
            print(f"error: {res.reason}", file=sys.stderr)
            return res.exit_code
        print(res.summary(), flush=True)
        args.plan = str(res.write(Path(args.out) / "plan.json"))

    return run_sim(
        args.task,
        plan_path=args.plan,
        lockstep=args.lockstep,
        out=args.out,
        cfg=_config(args),
        prefix=args.prefix,
        summary_path=args.summary,
        secure_robot=args.secure_robot,
        zenoh_config=args.zenoh_config,
    )


def _sigterm(*_):
    raise KeyboardInterrupt


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m executor", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="stream a plan to the robots (twin server or UR bridges)")
    r.add_argument("plan", help="plan.json written by the planner")
    r.add_argument("--connect", action="append", default=None, help=f"default {DEFAULT_ENDPOINT}")
    r.add_argument(
        "--rrd", default=None, help="Rerun recording (default runs/<task>-<stamp>-run.rrd)"
    )
    r.add_argument("--no-rrd", action="store_true", help="no recording")
    r.add_argument("--zenoh-config", default=None, help="Zenoh JSON5 file (auth, ACL)")
    r.add_argument(
        "--secure",
        default=None,
        metavar="CONFIG",
        help="executor secure config (YAML: user/password; docs/deploy.md)",
    )
    _add_exec_args(r)
    r.set_defaults(fn=_run)
    s = sub.add_parser("sim", help="start the twin, execute a plan on it, write a run folder")
    s.add_argument("task", help="built-in task name or task file path")
    s.add_argument("--plan", default=None, help="plan.json to execute (from the planner)")
    s.add_argument("--lockstep", action="store_true", help="lockstep twin (faster than real time)")
    s.add_argument("--out", default=None, help="run folder (default runs/<task>-<stamp>)")
    s.add_argument(
        "--secure",
        default=None,
        metavar="CONFIG",
        help="the executor's secure config (docs/deploy.md); needs --secure-robot",
    )
    s.add_argument(
        "--secure-robot",
        default=None,
        metavar="CONFIG",
        help="the twin's robot-side secure config (authentication, the cell's ACL)",
    )
    s.set_defaults(zenoh_config=None)
    g = s.add_argument_group("planning (when no --plan is given)")
    g.add_argument(
        "--mode",
        default="scene",
        help="selection: scene (default), full, ho, noebm, nomcmc, reorientbot",
    )
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--pairs", type=int, default=200)
    g.add_argument("--k", type=int, default=3)
    g.add_argument("--mcmc", type=int, default=5)
    add_plan_options(g)
    g.add_argument(
        "--rehearse",
        type=int,
        default=3,
        metavar="N",
        help="rehearse the planned tuple in a headless copy of the twin before running it; a "
        "tuple that fails there is skipped for the next-ranked, N rehearsals at most (0: off)",
    )
    _add_exec_args(s)
    s.set_defaults(fn=_sim)
    args = p.parse_args(argv)
    if getattr(args, "connect", None) is None and args.cmd == "run":
        args.connect = [DEFAULT_ENDPOINT]
    signal.signal(signal.SIGTERM, _sigterm)  # run the same cleanup as Ctrl-C
    try:
        return args.fn(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
