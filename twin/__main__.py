"""Twin command line: snapshot, view (and serve, from the execution layer).

python -m twin snapshot TASK -o out.png [--camera NAME]
python -m twin view TASK
"""

from __future__ import annotations

import argparse
import sys

from twin.cell import CellConfigError
from twin.task import TaskError


def _snapshot(args) -> int:
    from twin.render import render, write_png
    from twin.sim import Twin

    twin = Twin(args.task)
    twin.step(int(args.settle / twin.dt))
    rgb = render(twin.model, twin.data, camera=args.camera, width=args.width, height=args.height)
    print(f"wrote {write_png(args.out, rgb)}")
    return 0


def _view(args) -> int:
    import mujoco.viewer

    from twin.sim import Twin

    twin = Twin(args.task)
    with mujoco.viewer.launch_passive(twin.model, twin.data) as v:
        import time

        while v.is_running():
            t0 = time.perf_counter()
            twin.step()
            v.sync()
            time.sleep(max(0.0, twin.dt - (time.perf_counter() - t0)))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m twin", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("snapshot", help="render a task offscreen to PNG")
    s.add_argument("task", help="built-in task name or task file path")
    s.add_argument("-o", "--out", required=True, help="output PNG path")
    s.add_argument("--camera", default="cell/overview")
    s.add_argument("--width", type=int, default=960)
    s.add_argument("--height", type=int, default=720)
    s.add_argument("--settle", type=float, default=0.2, help="[s] physics before rendering")
    s.set_defaults(fn=_snapshot)
    v = sub.add_parser("view", help="interactive viewer (needs a display)")
    v.add_argument("task")
    v.set_defaults(fn=_view)
    try:
        from twin.server import add_serve_parser  # the execution layer adds `serve`

        add_serve_parser(sub)
    except ImportError:
        pass
    args = p.parse_args(argv)
    try:
        return args.fn(args)
    except (TaskError, CellConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
