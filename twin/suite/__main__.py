"""python -m twin.suite generate [--seed S] [--out DIR] | check [PATH ...] | sheet [DIR] [-o PNG]
| random --seed S --n N --out DIR [--no-sheet] [--reuse]

generate: the 60 task files (20 easy, 20 medium, 20 hard) under DIR (mjcf/tasks/suite);
check [PATH ...]: every task (files, suite folders, random sets: the tasks their index.json
lists) loads, compiles in the twin, needs >= 90 deg, rests, and has a target the object
rests at (exit 1 if not);
sheet: a labelled contact sheet of all tasks (docs/suite.png; of a random set: its tasks);
random: N tasks drawn from families with continuous parameters (twin/suite/randomset.py),
DIR/index.json and DIR/sheet.png.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from link.resources import SUITE_DIR, work_dir
from twin.suite.generate import GenerationError
from twin.suite.randomset import RandomSetError
from twin.task import TaskError

DEFAULT_SHEET = work_dir() / "docs" / "suite.png"


def _generate(args) -> int:
    from twin.suite.generate import generate

    tasks = generate(seed=args.seed, out=args.out)
    print(f"wrote {len(tasks)} tasks to {args.out}")
    return 0


def _paths(folder: Path) -> list[Path]:
    """The suite's task files, or a random set's (the tasks its index.json lists)."""
    from twin.suite.generate import suite_paths

    if (folder / "index.json").exists():  # python -m twin.suite random
        import json

        tasks = json.loads((folder / "index.json").read_text()).get("tasks", [])
        return [folder / t["file"] for t in tasks]
    return suite_paths(folder)


def _check(args) -> int:
    from twin.suite.checks import check_task

    bad = 0
    paths = []
    for arg in args.paths or [SUITE_DIR]:
        if arg.is_dir():
            paths += _paths(arg)
        elif arg.is_file():
            paths.append(arg)
        else:
            raise TaskError(arg, "no such task file or folder")
    for p in paths:
        problems = check_task(p, settle=not args.no_settle)
        for pr in problems:
            print(f"{p}: {pr}")
        bad += bool(problems)
    print(f"{len(paths) - bad}/{len(paths)} tasks pass")
    return 1 if bad else 0


def _random(args) -> int:
    from twin.suite.randomset import generate

    generate(args.seed, args.n, args.out, sheet=not args.no_sheet, reuse=args.reuse)
    return 0


def _sheet(args) -> int:
    from twin.suite.sheet import contact_sheet

    random_set = (args.dir / "index.json").exists()
    print(f"wrote {contact_sheet(args.dir, args.out, paths=_paths(args.dir), fit=random_set)}")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m twin.suite", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate", help="write the 60 task files")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--out", type=Path, default=SUITE_DIR)
    g.set_defaults(fn=_generate)
    c = sub.add_parser("check", help="load, compile and settle every task in the twin")
    c.add_argument("paths", nargs="*", type=Path, help="task files or folders (default: the suite)")
    c.add_argument("--no-settle", action="store_true", help="skip the physics rest check")
    c.set_defaults(fn=_check)
    r = sub.add_parser("random", help="draw a random task set (docs/suite.md)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--n", type=int, required=True, help="number of tasks")
    r.add_argument("--out", type=Path, required=True, help="folder of the set")
    r.add_argument("--no-sheet", action="store_true", help="skip DIR/sheet.png")
    r.add_argument(
        "--reuse", action="store_true", help="keep DIR when it holds this set, drawn by this code"
    )
    r.set_defaults(fn=_random)
    s = sub.add_parser("sheet", help="render the contact sheet PNG")
    s.add_argument("dir", nargs="?", type=Path, default=SUITE_DIR)
    s.add_argument("-o", "--out", type=Path, default=DEFAULT_SHEET)
    s.set_defaults(fn=_sheet)
    args = p.parse_args(argv)
    try:
        return args.fn(args)
    except (TaskError, RandomSetError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except GenerationError as e:  # a task no draw could satisfy (a generator bug)
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
