"""Twin benchmark: real-time factor of the cell with both arms moving and an object.

python -m benchmarks.twin_rtf [--task cup] [--seconds 10] [--out results/twin_bench]
(`make twin-bench`; formerly `python -m benchmarks.twin_rtf`)
"""

from __future__ import annotations

import argparse
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from twin.cell import ARMS
from twin.files import machine, write_results
from twin.sim import Twin


def run_bench(task: str = "cup", seconds: float = 10.0, out: str | Path | None = None) -> dict:
    twin = Twin(task)
    home = {a: twin.get_q(a) for a in ARMS}
    n = int(seconds / twin.dt)
    amp = np.array([0.4, 0.3, 0.4, 0.5, 0.5, 0.8])
    rates = []
    for _rep in range(3):
        twin.reset()
        t0 = time.perf_counter()
        for k in range(n):
            t = k * twin.dt
            for i, a in enumerate(ARMS):
                w = 2 * np.pi * (0.25 + 0.05 * i)
                twin.command(a, home[a] + amp * np.sin(w * t), amp * w * np.cos(w * t))
            twin.step()
        rates.append(seconds / (time.perf_counter() - t0))
    rtf = float(np.median(rates))
    payload = {
        "command": "make twin-bench",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "task": task,
        "simulated_s": seconds,
        "repeats": len(rates),
        "realtime_factor": rtf,
        "rows": [{"name": f"{task}_both_arms_moving", "realtime_factor": rtf}],
    }
    md = (
        "# Twin benchmark\n\n`make twin-bench`: both arms tracking sinusoids through the servo "
        f"emulation, object `{task}` on the table, one core.\n\n| task | real-time factor "
        f"(median of {len(rates)}) |\n|---|---|\n| {task} | {rtf:.1f}x |\n"
    )
    if out is not None:
        write_results(out, payload, md)
    print(f"real-time factor: {rtf:.1f}x (median of {len(rates)} x {seconds:.0f} s simulated)")
    return payload


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.twin_rtf", description=__doc__.splitlines()[0]
    )
    p.add_argument("--task", default="cup")
    p.add_argument("--seconds", type=float, default=10.0, help="[s] simulated time")
    p.add_argument("--out", default="results/twin_bench", help="path stem for .json/.md")
    args = p.parse_args(argv)
    run_bench(task=args.task, seconds=args.seconds, out=args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
