"""Twin benchmark: real-time factor of the cell with both arms moving and an object."""

from __future__ import annotations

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
