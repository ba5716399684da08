"""Shared pieces of the calibration commands: exit codes, links, run folders, cell configs."""

from __future__ import annotations

import sys
from datetime import UTC, datetime
from pathlib import Path

EXIT_OK, EXIT_STOPPED, EXIT_INPUT, EXIT_NO_ROBOT = 0, 1, 2, 3


def error(msg: str, code: int) -> int:
    print(f"error: {msg}", file=sys.stderr, flush=True)
    return code


def run_dir(kind: str) -> Path:
    from link.resources import runs_dir

    return runs_dir() / f"{kind}-{datetime.now(UTC).strftime('%Y%m%d-%H%M%S')}"


def add_link_args(p) -> None:
    from executor.link import DEFAULT_ENDPOINT, DEFAULT_LEASE_MS, P

    p.add_argument(
        "--connect",
        action="append",
        help=f"robot side endpoint, once per bridge (default {DEFAULT_ENDPOINT})",
    )
    p.add_argument("--prefix", default=P.DEFAULT_PREFIX, help="key prefix (default bicell)")
    p.add_argument(
        "--lease-ms", type=int, default=DEFAULT_LEASE_MS, help="Zenoh transport lease [ms]"
    )


def open_link(args):
    import zenoh

    from executor.link import DEFAULT_ENDPOINT, RobotLink

    endpoints = args.connect or [DEFAULT_ENDPOINT]
    try:
        return RobotLink(connect=endpoints, prefix=args.prefix, lease_ms=args.lease_ms)
    except zenoh.ZError as e:
        where = ", ".join(endpoints)
        print(f"error: no robot side at {where}: {str(e).split(' at ')[0]}", file=sys.stderr)
        return None


def cell_arg(path):
    from twin.cell import default_cell_path, load_cell

    return load_cell(default_cell_path() if path is None else path)
