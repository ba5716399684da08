"""`make bench`: every configuration over the reorientation suite, end to end, at scale.

    python -m benchmarks.suite [--suite mjcf/tasks/suite] [--configs full ho ...]
        [--seeds 1] [--quick] [--workers 2] [--ray ADDRESS] [--out results/bench]

One run = (task, configuration, seed): selection (or the ReorientBot baseline), motion for
the chosen tuple only, the 2 ms verification and the execution in the twin's physics
(benchmarks.paper.run_one: the same code as the built-in paper table). Every finished
run is appended as one JSON line to `<out>.runs.jsonl` (flushed and synced), so a sweep that
is killed loses nothing finished and a rerun skips what is done. Runs go to local worker
processes (`--workers`) or, with `--ray ADDRESS` (or RAY_ADDRESS), to Ray tasks on an
existing cluster (`pip install -e .[cluster]`). A run that raises inside a worker, or whose
worker process dies, is recorded as a failed run with its reason; the sweep goes on.

`<out>.json` / `<out>.md` (docs/results.md §2): a row per configuration and per configuration
and tier with the method's columns, Exec %, feasible_pct, Wilson 95 % intervals of Succ and
Exec, and traj_bound_ratio; `runs` holds every run.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from benchmarks import REPO, source_commit
from executor.metrics import plan_failure_class

CONFIGS = (
    "scene",
    "full",
    "ho",
    "noebm",
    "nomcmc",
    "reorientbot",
)  #: the default selection, then the method's configurations
TIERS = ("easy", "medium", "hard")
QUICK_PER_TIER = 4  #: --quick: the first 4 tasks of each tier (12 tasks)
Z95 = 1.959963984540054


# --- runs ---------------------------------------------------------------------------------


def _rel(path) -> str:
    """A task path relative to the repository when it is inside it (journal keys and results
    then read the same in every clone), else absolute."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(REPO))
    except ValueError:
        return str(p)


def run_key(task: str, config: str, seed: int) -> str:
    return f"{task}|{config}|{seed}"


def suite_tasks(suite: str | Path, quick: bool = False) -> list[Path]:
    """The suite's task files in tier order (easy, medium, hard, then any other)."""
    from twin.task import load_task

    files = sorted(Path(suite).glob("*.xml"))
    if not files:
        raise FileNotFoundError(f"{suite}: no task files (python -m twin.suite generate)")
    by_tier: dict[str, list[Path]] = {}
    for f in files:
        by_tier.setdefault(load_task(f).difficulty, []).append(f)
    order = [t for t in TIERS if t in by_tier] + sorted(set(by_tier) - set(TIERS))
    out = []
    for t in order:
        out += by_tier[t][:QUICK_PER_TIER] if quick else by_tier[t]
    return out


_CACHE: dict[str, tuple] = {}  #: worker-local: task path -> (Planner, Twin), last two tasks


def _models(task: str):
    if not Path(task).is_absolute():  # relative to the repository (journal keys)
        task = str(REPO / task)
    if task not in _CACHE:
        from planner.api import Planner
        from twin.sim import Twin

        if len(_CACHE) >= 2:
            _CACHE.pop(next(iter(_CACHE)))
        planner = Planner(task)
        _CACHE[task] = (planner, Twin(planner.task))
    return _CACHE[task]


def failed_run(task: str, config: str, seed: int, note: str, tier: str = "") -> dict:
    from benchmarks.paper import METRICS

    row = {k: float("nan") for k in METRICS}
    row.update(task=Path(task).stem, task_path=str(task), tier=tier, config=config, seed=seed)
    row.update(planned=False, feasible=False, succ_pct=0.0, exec_pct=0.0, cf=0, note=note)
    row.update(traj_bound_rad=float("nan"), traj_bound_ratio=float("nan"), failed=True)
    return row


def run_task(task: str, config: str, seed: int, pairs: int | None = None) -> dict:
    """One run in this process; never raises (an exception becomes a failed run)."""
    import torch

    from benchmarks.paper import run_one

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    tier = ""
    try:
        planner, twin = _models(task)
        tier = planner.task.difficulty
        row = run_one(planner, twin, config, seed, pairs=pairs)
        row.update(failed=False)
    except Exception as e:  # noqa: BLE001 (recorded with its reason; the sweep goes on)
        row = failed_run(task, config, seed, f"crash: {type(e).__name__}: {e}", tier)
    row.update(
        task=Path(task).stem, task_path=str(task), tier=tier, wall_s=time.perf_counter() - t0,
        commit=source_commit(),
    )  # fmt: skip
    return row


# --- the journal ----------------------------------------------------------------------------
class Journal:
    """One JSON line per finished run, appended and synced: a crash loses no finished run."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def load(self) -> dict[str, dict]:
        done: dict[str, dict] = {}
        if not self.path.exists():
            return done
        for line in self.path.read_text().splitlines():
            try:
                r = json.loads(line)
                done[run_key(r["task_path"], r["config"], r["seed"])] = r
            except (json.JSONDecodeError, KeyError, TypeError):
                continue  # a line cut by a kill: that run is redone
        return done

    def append(self, row: dict) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = json.dumps(row, default=_json_default, allow_nan=True) + "\n"
        with open(self.path, "a") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


# --- executors of runs ----------------------------------------------------------------------
Run = tuple[str, str, int]  # (task path, config, seed)


def _init_worker() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import threading

    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()


def _exit_with_parent(parent: int, period_s: float = 1.0) -> None:
    """A worker whose sweep died (killed by a signal it could not handle) exits too,
    instead of idling on as an orphan holding a model in memory."""
    while True:
        time.sleep(period_s)
        if os.getppid() != parent:
            os._exit(1)


def _pool(workers: int) -> ProcessPoolExecutor:
    """One run per worker process: OMPL seeds each planner's random generator from a
    per-process sequence (planner.motion.paths), so a process's earlier plans change the
    paths of its later ones; a fresh process per run makes each run's motion a function of
    the run alone (suite_medium_13 planned alone, twice: the same paths; after cup in the
    same process: different ones)."""
    import multiprocessing as mp

    return ProcessPoolExecutor(
        workers,
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        max_tasks_per_child=1,
    )


def run_local(
    todo: list[Run], workers: int, done: Callable[[dict], None], fn=run_task, pairs=None
) -> None:
    """Runs in `workers` processes, at most `workers` in flight. When a worker process dies,
    the runs in flight then are suspects: each is rerun alone in a fresh process, and the one
    that dies again is recorded as a failed run with its reason; the sweep goes on."""
    queue = collections.deque(todo)
    suspects: collections.deque[Run] = collections.deque()
    pool = _pool(workers)
    inflight: dict = {}  # future -> (run, alone)
    try:
        while queue or suspects or inflight:
            submit_failed = False
            try:
                if suspects:  # one at a time, so a run that kills its worker kills only itself
                    if not inflight:
                        r = suspects[0]
                        inflight[pool.submit(fn, *r, pairs)] = (r, True)
                        suspects.popleft()
                else:
                    while queue and len(inflight) < workers:
                        r = queue[0]
                        inflight[pool.submit(fn, *r, pairs)] = (r, False)
                        queue.popleft()
            except BrokenProcessPool:  # a worker died since the last wait: a new pool
                submit_failed = True
            finished, _ = wait(set(inflight), return_when=FIRST_COMPLETED)
            broken = submit_failed
            for f in finished:
                r, alone = inflight.pop(f)
                try:
                    done(f.result())
                except BrokenProcessPool:
                    broken = True
                    if alone:
                        note = "crash: the worker process died during this run"
                        done(failed_run(r[0], r[1], r[2], note))
                    else:
                        suspects.append(r)
            if broken:
                suspects.extend(r for r, _ in inflight.values())  # taken down with it
                inflight.clear()
                pool.shutdown(wait=False, cancel_futures=True)
                pool = _pool(workers)
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def run_ray(todo: list[Run], address: str | None, done, fn=run_task, pairs=None, **init) -> None:
    """Runs as Ray tasks (one CPU each) on the cluster at `address` (None: a local one)."""
    try:
        import ray
    except ImportError:
        raise SystemExit("error: --ray needs Ray: pip install -e '.[cluster]'") from None
    if not ray.is_initialized():
        ray.init(address=address, **init)
    remote = ray.remote(num_cpus=1, max_retries=0, max_calls=1)(fn)  # fresh process: _pool
    refs = {remote.remote(*r, pairs): r for r in todo}
    pending = list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        for ref in ready:
            r = refs[ref]
            try:
                done(ray.get(ref))
            except Exception as e:  # noqa: BLE001 (a worker that died: recorded, not fatal)
                done(failed_run(r[0], r[1], r[2], f"crash: {type(e).__name__}: {e}"))


# --- aggregation ----------------------------------------------------------------------------
def wilson(k: int, n: int, z: float = Z95) -> list[float]:
    """95 % Wilson score interval [lo, hi] of k successes in n, in percent."""
    if n == 0:
        return [float("nan"), float("nan")]
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [100 * max(0.0, mid - half), 100 * min(1.0, mid + half)]


def _median_planned(runs: list[dict], key: str) -> float:
    """The median of `key` over the planned runs that have a finite one; math.nan (one
    object, so that rows without it compare equal) when none has."""
    v = np.array([r.get(key, np.nan) for r in runs if r["planned"]], float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else math.nan


def aggregate(name: str, runs: list[dict], **extra) -> dict:
    from benchmarks.paper import aggregate as paper_aggregate

    row = paper_aggregate(name, runs, **extra)
    n = len(runs)
    succ = sum(r["succ_pct"] > 0 for r in runs)
    exe = sum(r["exec_pct"] > 0 for r in runs)
    row.update(
        feasible_pct=100.0 * sum(bool(r.get("feasible")) for r in runs) / n if n else np.nan,
        succ_ci95=wilson(succ, n),
        exec_ci95=wilson(exe, n),
        traj_bound_ratio=_median_planned(runs, "traj_bound_ratio"),
        failed=sum(bool(r.get("failed")) for r in runs),
        # planned tuples the physics rehearsal ranked down (configurations with rehearse=N)
        rehearsed_out=int(sum(r.get("rehearsed_out", 0) for r in runs)),
        # executions that do not count, by class (executor.metrics.FAILURE_CLASSES)
        failures=dict(collections.Counter(r["failure"] for r in runs if r.get("failure"))),
        # runs without a plan, by the stage and reason that ended them (from their note)
        plan_failures=dict(
            collections.Counter(
                plan_failure_class(r.get("note", ""))
                for r in runs
                if not r.get("planned") and not r.get("failed")
            )
        ),  # fmt: skip
        exec_of_succ=float(exe / succ) if succ else float("nan"),
    )
    row["cycle_s"] = _median_planned(runs, "cycle_s")  # the plans' length home to home
    # the runs some strategy could do: all but those whose task has an end no grasp can take
    graspable = [r for r in runs if r.get("planned") or r.get("failed")
                 or plan_failure_class(r.get("note", "")) != "end not graspable"]  # fmt: skip
    row.update(graspable_runs=len(graspable), planned_of_graspable_pct=(
        100.0 * sum(bool(r.get("planned")) for r in graspable) / len(graspable)
        if graspable else float("nan")))  # fmt: skip
    return row


def rows_of(runs: list[dict], configs: Iterable[str], group_by: Iterable[str] = ()) -> list[dict]:
    """Rows per configuration, per configuration and tier, per strategy (see below) and,
    after those, per configuration and value of each key in group_by (a task file's custom
    text, in each run under that key: `tier` "<key> <value>", `group` the key)."""
    configs = [c for c in configs if any(r["config"] == c for r in runs)]
    rows = [aggregate(c, [r for r in runs if r["config"] == c]) for c in configs]
    tiers = [t for t in TIERS if any(r["tier"] == t for r in runs)]
    tiers += sorted({r["tier"] for r in runs} - set(TIERS))
    for t in tiers:
        for c in configs:
            sub = [r for r in runs if r["config"] == c and r["tier"] == t]
            if sub:
                rows.append(aggregate(c, sub, tier=t))
    # a configuration whose plans took more than one strategy: a row per strategy (its planned
    # runs; Succ and Exec over them) and the share of each in the configuration's row
    for c in configs:
        planned = [r for r in runs if r["config"] == c and r["planned"]]
        strategies = sorted({r.get("strategy", "handover") for r in planned})
        row = next(r for r in rows if r["name"] == c and "tier" not in r)
        row["strategy_pct"] = {s: 100.0 * sum(r.get("strategy", "handover") == s for r in planned)
                               / len(planned) for s in strategies}  # fmt: skip
        if len(strategies) > 1:
            for s in strategies:
                sub = [r for r in planned if r.get("strategy", "handover") == s]
                rows.append(aggregate(c, sub, tier=f"strategy {s}", strategy=s))
    for key in group_by:
        for v in sorted({str(r.get(key, "")) for r in runs}):
            for c in configs:
                sub = [r for r in runs if r["config"] == c and str(r.get(key, "")) == v]
                if sub:
                    rows.append(aggregate(c, sub, tier=f"{key} {v}", group=key, **{key: v}))
    return rows


def task_texts(path: str | Path, keys: Iterable[str]) -> dict[str, str]:
    """The task file's custom texts `keys` (`<custom><text name=... data=...>`; "" if absent)."""
    import xml.etree.ElementTree as ET

    p = Path(path)
    root = ET.parse(p if p.is_absolute() else REPO / p).getroot()
    texts = {t.get("name"): t.get("data", "") for t in root.iter("text")}
    return {k: texts.get(k, "") for k in keys}


COLUMNS = (
    ("traj_delta_rad", "Traj Δ [rad]", "{:.2f}"),
    ("traj_len_m", "Traj len [m]", "{:.2f}"),
    ("dur_s", "Dur [s]", "{:.2f}"),
    ("cycle_s", "cycle p50 [s]", "{:.2f}"),
    ("pk_conf", "PK conf", "{:.2f}"),
    ("pl_conf", "PL conf", "{:.2f}"),
    ("rg_cost", "RG cost", "{:.3f}"),
    ("pk_ca_pct", "PK CA %", "{:.0f}"),
    ("pl_ca_pct", "PL CA %", "{:.0f}"),
    ("cf", "CF", "{:.1f}"),
    ("plan_time_s", "plan [s]", "{:.2f}"),
    ("feasible_pct", "feasible %", "{:.0f}"),
    ("traj_bound_ratio", "Δ / bound", "{:.2f}"),
)


PAIRED = (("traj_delta_rad", "Traj Δ [rad]"), ("dur_s", "Dur [s]"), ("cycle_s", "cycle [s]"))


def paired(runs: list[dict], configs: list[str]) -> list[dict]:
    """Each configuration against the first (the reference) on the (task, seed) runs both
    planned: their means of PAIRED and the relative difference (a configuration that plans
    few runs is compared where it did, not against the reference's harder ones)."""
    if not configs:
        return []
    ref = configs[0]
    by = {(r["config"], r["task_path"], r["seed"]): r for r in runs if r.get("planned")}
    out = []
    for c in configs[1:]:
        keys = [(t, s) for (cc, t, s) in by if cc == c and (ref, t, s) in by]
        row = {"config": c, "reference": ref, "runs": len(keys)}
        for k, _ in PAIRED:
            a = [by[(c, t, s)].get(k, np.nan) for t, s in keys]  # runs journalled before a key
            b = [by[(ref, t, s)].get(k, np.nan) for t, s in keys]  # existed have NaN
            ma = float(np.mean(a)) if a else float("nan")
            mb = float(np.mean(b)) if b else float("nan")
            row[k] = [mb, ma, (mb - ma) / ma * 100 if a and ma else float("nan")]
        out.append(row)
    return out


def _cell(v, fmt) -> str:
    if isinstance(v, float) and not math.isfinite(v):
        return "–"
    return fmt.format(v)


def _ci(v: float, ci: list[float]) -> str:
    if not math.isfinite(ci[0]):
        return "–"
    return f"{v:.1f} [{ci[0]:.0f}, {ci[1]:.0f}]"


def _counts(d: dict | None) -> str:
    """'class n, class n' largest first, or a dash."""
    return ", ".join(f"{k} {v}" for k, v in sorted((d or {}).items(), key=lambda kv: -kv[1])) or "–"


def markdown(doc: dict) -> str:
    head = ["config", "tier", "runs", "planned", "Succ % [95 % CI]", "Exec % [95 % CI]"]
    head += [c[1] for c in COLUMNS]
    lines = [
        "# Reorientation suite: every configuration end to end",
        "",
        f"`{doc['command']}` at commit {doc.get('commit') or '?'} on {doc['date']}, "
        f"{doc['machine']}; wall {doc['wall_s']:.0f} s "
        f"for the {doc['new_runs']} runs of this invocation ({doc['workers']})"
        + (
            f"; table rewritten from the journal on {doc['rewritten']}."
            if doc.get("rewritten")
            else "."
        ),  # fmt: skip
        "",
        f"{len(doc['tasks'])} tasks ({doc['suite']}), seeds {doc['seeds']}, configurations "
        f"{', '.join(doc['configs'])}. One run: selection, motion for the chosen tuple only, "
        "every 2 ms sample verified (Succ), executed in the twin's physics (Exec: within 2 cm "
        "and 15 deg of the target, never dropped). Means over the runs that produced a plan; "
        "Succ, Exec, CF, plan time and feasible % over all runs; Wilson 95 % intervals; "
        "Δ / bound: median of Traj Δ over the straight joint-space travel between the same key "
        "configurations.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in doc["rows"]:
        cells = [r["name"], r.get("tier", "all"), str(r["runs"]), str(r["planned"])]
        cells += [_ci(r["succ_pct"], r["succ_ci95"]), _ci(r["exec_pct"], r["exec_ci95"])]
        cells += [_cell(r[k], f) for k, _, f in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    pr = doc.get("paired") or []
    if pr:
        ref = pr[0]["reference"]
        lines += [
            "",
            f"Paired with `{ref}` on the (task, seed) runs both planned (mean `{ref}` / mean "
            f"config; the difference relative to the config's: negative = `{ref}` lower):",
            "",
            "| config | runs both planned | " + " | ".join(n for _, n in PAIRED) + " |",
            "|" + "---|" * (2 + len(PAIRED)),
        ]
        for r in pr:
            cells = [r["config"], str(r["runs"])]
            for k, _ in PAIRED:
                b, a, d = r[k]
                cells.append("–" if not r["runs"] else f"{b:.2f} / {a:.2f} ({d:+.0f} %)")
            lines.append("| " + " | ".join(cells) + " |")
    made = collections.Counter(
        (r.get("commit") or "?", r["config"]) for r in doc["runs"]
    )  # fmt: skip
    if made:
        by_commit: dict = {}
        for (c, cfg), n in made.items():
            by_commit.setdefault(c, []).append(f"{cfg} {n}")
        lines += ["", "Runs made at commit: " + "; ".join(
            f"{c} ({', '.join(v)})" for c, v in by_commit.items()) + "."]  # fmt: skip
    failed = [r for r in doc["runs"] if r.get("failed")]
    tops = [r for r in doc["rows"] if "tier" not in r]
    if any(r.get("failures") or r.get("plan_failures") for r in tops):
        lines += ["", "Failed runs by the stage and reason that ended them (no plan: "
                  "executor.metrics.PLAN_FAILURE_CLASSES; planned but not executed: "
                  "FAILURE_CLASSES, docs/failures.md):", "",
                  "| config | no plan | lost in the twin |", "|---|---|---|"]  # fmt: skip
        for r in tops:
            lines.append(f"| {r['name']} | {_counts(r.get('plan_failures'))} | "
                         f"{_counts(r.get('failures'))} |")  # fmt: skip
        lines += ["", "Planned, of the runs whose ends a dense check found graspable (all but "
                  "`end not graspable`): " + "; ".join(
                      f"{r['name']} {r['planned_of_graspable_pct']:.1f} % of "
                      f"{r['graspable_runs']}" for r in tops
                      if r.get("graspable_runs") is not None) + "."]  # fmt: skip
    lines += ["", f"Runs that crashed (recorded, not lost): {len(failed)}."]
    for r in failed[:20]:
        lines.append(f"- {r['task']} {r['config']} seed {r['seed']}: {r['note']}")
    lines += ["", "Per run: `runs` in the JSON file (task, tier, seed, note when it failed).", ""]
    return "\n".join(lines)


# --- the command ----------------------------------------------------------------------------
def sweep(
    tasks: list[Path],
    configs: list[str],
    seeds: list[int],
    out: str | Path,
    workers: int = 2,
    ray_address: str | None = None,
    fn=run_task,
    pairs: int | None = None,
    progress: bool = True,
    command: str = "make bench",
    ray_init: dict | None = None,
    group_by: Iterable[str] = (),
) -> dict:
    """Run what is not done yet, then write <out>.json/.md from every run in the journal.
    group_by: custom texts of the task files (e.g. family) that get rows of their own."""
    from tqdm import tqdm

    from twin.files import machine, write_results

    out = Path(out)
    journal = Journal(out.with_name(out.name + ".runs.jsonl"))
    done = journal.load()
    runs = [(_rel(t), c, s) for t in tasks for s in seeds for c in configs]
    todo = [r for r in runs if run_key(*r) not in done]
    print(
        f"[bench] {len(runs)} runs ({len(tasks)} tasks x {len(configs)} configurations x "
        f"{len(seeds)} seeds): {len(runs) - len(todo)} done before, {len(todo)} to run",
        flush=True,
    )
    bar = tqdm(total=len(todo), disable=not progress or not todo, unit="run", smoothing=0.1)
    t0 = time.time()

    def finished(row: dict) -> None:
        journal.append(row)
        done[run_key(row["task_path"], row["config"], row["seed"])] = row
        bar.set_postfix_str(f"{row['task']} {row['config']} {row.get('note', '')[:40]}")
        bar.update(1)

    if todo:
        if ray_address is not None or ray_init:
            where = f"Ray at {ray_address or 'a local instance'}"
            run_ray(todo, ray_address, finished, fn, pairs, **(ray_init or {}))
        else:
            where = f"{workers} local worker processes"
            run_local(todo, workers, finished, fn, pairs)
    else:
        where = "nothing to run"
    bar.close()
    keys = [run_key(*r) for r in runs]
    all_runs = [done[k] for k in keys if k in done]
    group_by = list(group_by)
    if group_by:
        texts = {t: task_texts(t, group_by) for t in {r["task_path"] for r in all_runs}}
        for r in all_runs:
            r.update(texts[r["task_path"]])
    doc = {
        "command": command,
        "commit": source_commit(),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine("torch threads 1 per worker"),
        "suite": _rel(Path(tasks[0]).parent) if tasks else "",
        "tasks": [Path(t).stem for t in tasks],
        "configs": list(configs),
        "seeds": list(seeds),
        "pairs": pairs,
        "workers": where,
        "new_runs": len(todo),
        "wall_s": time.time() - t0,
        "rows": rows_of(all_runs, configs, group_by),
        "paired": paired(all_runs, list(configs)),
        "runs": all_runs,
    }
    prev = out.with_name(out.name + ".json")
    if not todo and prev.exists():  # the table rewritten from the journal: keep who ran it
        try:
            old = json.loads(prev.read_text())
            if old.get("configs") == doc["configs"] and old.get("tasks") == doc["tasks"]:
                keep = ("command", "commit", "date", "machine", "workers", "new_runs", "wall_s")
                doc.update({k: old[k] for k in keep if k in old})
                doc["rewritten"] = datetime.now(UTC).isoformat(timespec="seconds")
        except (OSError, ValueError, KeyError):
            pass
    write_results(out, doc, markdown(doc))
    print(f"[bench] wrote {out}.json and {out}.md ({len(all_runs)} runs)", flush=True)
    return doc


def main(argv=None) -> int:
    from twin.task import SUITE_DIR, TaskError

    ap = argparse.ArgumentParser(prog="python -m benchmarks.suite", description=__doc__)
    ap.add_argument("--suite", default=str(SUITE_DIR), help="folder of task files")
    ap.add_argument("--tasks", nargs="+", default=None, help="task files (instead of --suite)")
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_PER_TIER} tasks per tier")
    ap.add_argument(
        "--configs",
        nargs="+",
        default=None,
        help=f"default {' '.join(CONFIGS)}; overrides as in full:k=5,mcmc=3",
    )
    ap.add_argument("--seeds", type=int, default=1, help="seeds per task and configuration")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--pairs", type=int, default=None, help="N for smoke runs (default: paper)")
    ap.add_argument("--workers", type=int, default=max(1, min(2, os.cpu_count() or 1)))
    ap.add_argument("--ray", default=os.environ.get("RAY_ADDRESS"), help="Ray cluster address")
    ap.add_argument("--out", default="results/bench")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument(
        "--group-by",
        nargs="+",
        default=[],
        metavar="TEXT",
        help="custom texts of the task files (e.g. family) to add rows by",
    )
    args = ap.parse_args(argv)
    from benchmarks.paper import parse_config

    configs = args.configs or list(CONFIGS)
    try:
        for c in configs:
            parse_config(c)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        tasks = [Path(t) for t in args.tasks] if args.tasks else suite_tasks(args.suite, args.quick)
        from twin.task import load_task

        for t in tasks:
            load_task(t)  # a bad task file: one line, exit 2, before anything runs
    except (TaskError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    cmd = (
        "make bench" + (" QUICK=1" if args.quick else "")
        if not argv and not sys.argv[1:]
        else (
            " ".join(["python -m benchmarks.suite", *(argv if argv is not None else sys.argv[1:])])
        )
    )
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    sweep(tasks, configs, seeds, args.out, args.workers, args.ray, pairs=args.pairs,
          progress=not args.no_progress, command=cmd, group_by=args.group_by)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
