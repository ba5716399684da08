"""Selection fingerprint: what the selections choose, to show that a refactor changed nothing.

    python -m benchmarks.fingerprint [--modes scene full ho noebm nomcmc] [--seed 0]
        [--tasks cup t_brick ...] [--out results/selection_fingerprint.json]
    python -m benchmarks.fingerprint --check results/selection_fingerprint.json [--tasks ...]

For each task (default: the three built-in tasks and every suite task) and mode at one seed:
feasible, CF, the reason line, the chosen tuple's roles, key poses and every configuration it
carries, its energy terms, and the batch means of the terms. `--check` recomputes the
entries of a committed file (or the named subset) and lists every difference (poses and
configurations to 1e-9, energies to 1e-6); exit 1 when any differs. Timing plays no part.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from link.resources import SUITE_DIR
from planner.selection import SamplerConfig, Selector
from twin.files import atomic_write
from twin.task import BUILTIN_TASKS


def fingerprint(sel) -> dict:
    """The comparable content of a Selection (JSON-ready)."""
    b = sel.best
    d = {"feasible": bool(sel.feasible), "cf": int(sel.cf), "reason": sel.reason}
    d["key_poses"] = (
        {k: np.asarray(v).tolist() for k, v in b.key_poses.as_dict().items()} if b else {}
    )
    d["q"] = {k: np.asarray(v).tolist() for k, v in b.q.items()} if b else {}
    d["roles"] = list(b.roles) if b else []
    d["energies"] = {k: float(v) for k, v in sel.energies.items()}
    d["mean_terms"] = {k: float(v) for k, v in sel.mean_terms.items()}
    d["tuples"] = len(sel.tuples)
    return d


def _close(a, b, tol) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and bool(np.all((np.abs(a - b) <= tol) | (np.isnan(a) & np.isnan(b))))


def differences(ref: dict, new: dict) -> list[str]:
    """What differs between two fingerprints of one (task, mode)."""
    out = [f"{k} {ref[k]!r} -> {new[k]!r}" for k in ("feasible", "cf", "roles", "tuples", "reason")
           if ref.get(k) != new.get(k)]  # fmt: skip
    for field, tol in (("key_poses", 1e-9), ("q", 1e-9), ("energies", 1e-6), ("mean_terms", 1e-5)):
        r, n = ref.get(field, {}), new.get(field, {})
        for k in sorted(set(r) | set(n)):
            if k not in r or k not in n or not _close(r[k], n[k], tol):
                out.append(f"{field}.{k}")
    return out


def task_list(names: list[str] | None) -> list[str]:
    if names:
        return names
    return [*BUILTIN_TASKS, *sorted(str(p) for p in Path(SUITE_DIR).glob("*.xml"))]


def run(tasks, modes, seed: int, log=print) -> dict:
    torch.set_num_threads(1)
    out = {}
    for t in tasks:
        s = Selector(t)
        for m in modes:
            sel = s.select(SamplerConfig(mode=m, seed=seed))
            key = f"{Path(t).stem}/{m}/{seed}"
            out[key] = fingerprint(sel)
            log(f"[fingerprint] {key}: CF {sel.cf}" + ("" if sel.feasible else " (none)"))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.fingerprint", description=__doc__)
    p.add_argument("--modes", nargs="+", default=["scene"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tasks", nargs="+", default=None, help="task names or files")
    p.add_argument("--out", default="results/selection_fingerprint.json")
    p.add_argument("--check", default=None, help="a committed fingerprint file to compare with")
    args = p.parse_args(argv)
    if args.check:
        ref = json.loads(Path(args.check).read_text())["entries"]
        keys = [k for k in ref if not args.tasks or k.split("/")[0] in
                {Path(t).stem for t in args.tasks}]  # fmt: skip
        bad = 0
        for key in keys:
            name, mode, seed = key.split("/")
            task = name if name in BUILTIN_TASKS else str(Path(SUITE_DIR) / f"{name}.xml")
            new = run([task], [mode], int(seed), log=lambda _m: None)[key]
            diff = differences(ref[key], new)
            bad += bool(diff)
            print(f"[fingerprint] {key}: " + ("same" if not diff else "DIFFERS " + ", ".join(diff)))
        print(f"[fingerprint] {len(keys) - bad} of {len(keys)} the same")
        return 1 if bad else 0
    entries = run(task_list(args.tasks), args.modes, args.seed)
    doc = {"command": "python -m benchmarks.fingerprint " + " ".join(argv or sys.argv[1:]),
           "entries": entries}  # fmt: skip
    atomic_write(args.out, json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
