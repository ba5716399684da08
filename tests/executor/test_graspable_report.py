"""benchmarks.graspable: runs split by the one-arm check's verdict on the task's ends."""

import json
import subprocess
import sys
from pathlib import Path

from benchmarks.graspable import end_verdicts, markdown, summarize

ROOT = Path(__file__).resolve().parents[2]


def _row(cfg, task, planned, succ, exe, seed=0, note=""):
    return {"config": cfg, "task": task, "task_path": f"{task}.xml", "seed": seed,
            "planned": planned, "succ_pct": 100.0 * succ, "exec_pct": 100.0 * exe,
            "note": note}  # fmt: skip


def test_summarize_counts_graspable_runs_and_plans_on_the_others():
    ends = {
        "a.xml": {"pick": ["left"], "place": ["right"], "verdict": "infeasible"},
        "b.xml": {"pick": ["left", "right"], "place": ["left"], "verdict": "direct"},
        "c.xml": {"pick": [], "place": ["left"], "verdict": "infeasible"},
        "d.xml": {"pick": [], "place": [], "verdict": "infeasible"},
    }
    rows = [
        _row("sim", "a", True, 1, 1),
        _row("sim", "b", True, 1, 0, note="rehearsal: dropped"),
        _row("sim", "b", False, 0, 0, seed=1, note="no feasible tuple"),
        _row("sim", "c", False, 0, 0),
        _row("sim", "d", True, 1, 1),  # planned where the check found no grasp: it missed
        _row("full", "a", False, 0, 0),
        _row("full", "d", False, 0, 0),  # graspable by the other configuration's plan
    ]
    s = summarize(rows, ends)
    sim = s["sim"]
    assert (sim["runs"], sim["graspable_runs"], sim["planned"]) == (5, 4, 3)
    assert sim["planned_pct"] == 75.0 and sim["exec_pct"] == 50.0
    assert sim["ungraspable_runs"] == 1 and sim["ungraspable_tasks"] == ["c"]
    assert sim["check_missed"] == ["d"]
    assert len(sim["lost_graspable"]) == 2 and sim["lost_graspable"][0].startswith("b s0")
    assert s["full"]["graspable_runs"] == 2 and s["full"]["planned"] == 0
    md = markdown({"command": "x", "date": "d", "machine": "m", "wall_s": 1.0,
                   "runs_files": ["r.jsonl"], "configs": s})  # fmt: skip
    assert "| sim | 5 | 4 | 75.0 [" in md and "grasps: c;" in md and "none: d." in md


def test_end_verdicts_on_a_built_in_task():
    v = end_verdicts(["cup"], log=lambda *_: None)["cup"]
    assert v["pick"] and v["place"] and v["verdict"] == "direct"


def _report(journal, out):
    """python -m benchmarks.graspable on one journal."""
    cmd = [sys.executable, "-m", "benchmarks.graspable", "--runs", str(journal), "--out", str(out)]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_a_missing_journal_is_one_line_exit_2(tmp_path):
    r = _report(tmp_path / "none.jsonl", tmp_path / "out")
    assert r.returncode == 2 and "no such journal" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out.json").exists()
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps(_row("sim", "a", True, 1, 1)) + "\n{oops\n")
    r = _report(bad, tmp_path / "out")
    assert r.returncode == 2 and "bad.jsonl:2: not a JSON row" in r.stderr
    bad.write_text(json.dumps({"config": "sim"}) + "\n")
    r = _report(bad, tmp_path / "out")
    assert r.returncode == 2 and "bad.jsonl:1: not a run" in r.stderr


def test_a_run_appended_again_counts_once_its_last_row(tmp_path):
    from benchmarks.graspable import read_runs

    j = tmp_path / "j.runs.jsonl"
    rows = [_row("sim", "a", False, 0, 0, note="crash"), _row("sim", "a", True, 1, 1),
            _row("sim", "a", True, 1, 1, seed=1)]  # fmt: skip
    j.write_text("".join(json.dumps(r) + "\n" for r in rows))
    got = read_runs([j])
    assert len(got) == 2 and got[0]["planned"] and got[0]["seed"] == 0
