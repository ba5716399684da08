"""`python -m calibration collect|solve|excite|servo|camera` (docs/calibration.md).

Exit codes: 0 done, 1 stopped by the robot side, 2 bad input (one line on stderr; no file
changed), 3 no robot answering.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from calibration.cli import (
    EXIT_INPUT,
    EXIT_NO_ROBOT,
    EXIT_OK,
    EXIT_STOPPED,
    add_link_args,
    cell_arg,
    error,
    open_link,
    run_dir,
)


# --- collect --------------------------------------------------------------------------------
def cmd_collect(args) -> int:
    import numpy as np

    from calibration.collect import collect, grid_targets
    from calibration.stream import StreamError
    from twin.cell import CellConfigError

    try:
        cell = cell_arg(args.cell)
        auto = cell_arg(args.auto) if args.auto else None
        if args.targets:
            targets = _read_targets(args.targets)
        else:
            targets = grid_targets(cell.handover_center, args.grid_size, args.grid_n)
    except (CellConfigError, ValueError) as e:
        return error(str(e), EXIT_INPUT)
    n = len(targets) if args.points is None else min(args.points, len(targets))
    if auto is None and args.points is not None and args.points > len(targets):
        targets = np.vstack([targets, np.full((args.points - len(targets), 3), np.nan)])
        n = args.points
    out = Path(args.out) if args.out else run_dir("calibration") / "pairs.json"
    tools = {"left": args.tool_left, "right": args.tool_right}
    link = open_link(args)
    if link is None:
        return EXIT_NO_ROBOT
    try:
        mode = "auto (driving the twin)" if auto else "guided"
        print(f"collect: {n} points, {mode}; pairs -> {out}", flush=True)
        targets = [None if np.isnan(t).any() else t for t in targets]
        got = collect(link, cell, out, tools, targets, n, auto=auto, settle_s=args.settle)
    except StreamError as e:
        msg = str(e)
        return error(msg, EXIT_NO_ROBOT if msg.startswith("no robot") else EXIT_STOPPED)
    except KeyboardInterrupt:
        return error("interrupted; the pairs recorded so far are saved", 130)
    finally:
        link.close()
    print(f"collect: {got} pairs in {out}" + ("" if got >= 6 else " (solve needs >= 6)"))
    return EXIT_OK


def _read_targets(path: str):
    import json

    import numpy as np

    try:
        t = np.asarray(json.loads(Path(path).read_text()), dtype=float)
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot read targets ({e})") from None
    if t.ndim != 2 or t.shape[1] != 3 or not np.all(np.isfinite(t)):
        raise ValueError(f"{path}: targets must be a JSON list of [x, y, z] world points [m]")
    return t


# --- solve ----------------------------------------------------------------------------------
def cmd_solve(args) -> int:
    from calibration.cellfile import CellWriteError
    from calibration.pairs import PairsError
    from calibration.register import RegistrationError
    from calibration.solve import report, solve, write
    from twin.cell import CellConfigError

    try:
        cell = cell_arg(args.cell)
        res = solve(
            Path(args.pairs),
            cell,
            reference=args.reference,
            outlier_m=args.outlier_mm / 1000,
            min_spread=args.min_spread_mm / 1000,
            min_thickness=args.min_thickness_mm / 1000,
            allow_coplanar=args.allow_coplanar,
            bootstrap=args.bootstrap,
        )
        backup = None if args.dry_run else write(res, cell.path, Path(args.pairs))
    except (PairsError, RegistrationError, CellConfigError, CellWriteError) as e:
        return error(f"{e}; the cell config is unchanged", EXIT_INPUT)
    paths = report(res, Path(args.pairs).parent, cell.path, backup)
    r = res.reg
    dpos, drot = res.correction
    print(
        f"solve: {res.other} base corrected by {dpos * 1000:.2f} mm, {drot:.3f} deg; RMS "
        f"{r.rms * 1000:.2f} mm over {int(r.inliers.sum())}/{len(r.inliers)} pairs; std "
        f"{r.t_std.max() * 1000:.2f} mm, {r.rot_std_deg.max():.3f} deg"
    )
    for n in r.notes:
        print(f"  {n}")
    where = f"written to {cell.path} (previous: {backup.name})" if backup else "not written"
    print(f"  cell config {where}; report {paths[1]}")
    return EXIT_OK


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m calibration", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)

    c = sub.add_parser("collect", help="record paired tool points of both arms over Zenoh")
    add_link_args(c)
    c.add_argument("--cell", help="nominal cell config (default $BICELL_CELL or mjcf/cell)")
    c.add_argument("--out", help="pairs file (default runs/calibration-<stamp>/pairs.json)")
    c.add_argument("--points", type=int, help="number of points (default: every target)")
    c.add_argument("--targets", help="JSON list of [x, y, z] world target points [m]")
    c.add_argument("--grid-size", type=float, default=0.4, help="[m] default grid's cube edge")
    c.add_argument("--grid-n", type=int, default=3, help="default grid: n^3 points")
    for arm in ("left", "right"):
        c.add_argument(
            f"--tool-{arm}",
            type=float,
            nargs=3,
            default=[0.0, 0.0, 0.25],
            metavar=("X", "Y", "Z"),
            help=f"[m] {arm} tool point in its flange frame (default 0 0 0.25)",
        )
    c.add_argument("--auto", metavar="TWIN_CELL", help="drive the twin served with TWIN_CELL")
    c.add_argument("--settle", type=float, default=0.3, help="[s] auto: hold before recording")
    c.set_defaults(fn=cmd_collect)

    s = sub.add_parser("solve", help="fit the base transform, write the cell config")
    s.add_argument("pairs", help="pairs.json from collect")
    s.add_argument("--cell", help="cell config to update (default $BICELL_CELL or mjcf/cell)")
    s.add_argument("--reference", choices=("left", "right"), default="left")
    s.add_argument("--outlier-mm", type=float, default=10.0, help="outlier residual [mm]")
    s.add_argument("--min-spread-mm", type=float, default=50.0, help="collinearity limit [mm]")
    s.add_argument("--min-thickness-mm", type=float, default=20.0, help="coplanarity [mm]")
    s.add_argument("--allow-coplanar", action="store_true")
    s.add_argument("--bootstrap", type=int, default=400, help="bootstrap resamples")
    s.add_argument("--dry-run", action="store_true", help="report only, write no cell config")
    s.set_defaults(fn=cmd_solve)

    from calibration.servo_cli import add_servo_parsers

    add_servo_parsers(sub)
    from calibration.camera_cli import add_camera_parser

    add_camera_parser(sub)
    args = ap.parse_args(argv)
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
