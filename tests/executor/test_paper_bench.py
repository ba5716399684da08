"""The paper-table benchmark: aggregation rules and one real end-to-end row."""

import json
import math

from executor.paper_bench import METRICS, aggregate, main, markdown


def _run(planned, succ, exec_, traj=float("nan"), cf=0):
    r = {k: float("nan") for k in METRICS}
    r.update(planned=planned, succ_pct=succ, exec_pct=exec_, traj_delta_rad=traj, cf=cf)
    r["plan_time_s"] = 1.0
    return r


def test_aggregate_means_over_planned_and_rates_over_all():
    runs = [_run(True, 100.0, 100.0, 4.0, 10), _run(True, 0.0, 0.0, 6.0, 2), _run(False, 0, 0)]
    row = aggregate("full", runs, tier="easy")
    assert row["runs"] == 3 and row["planned"] == 2 and row["tier"] == "easy"
    assert row["traj_delta_rad"] == 5.0  # over the two plans
    assert math.isclose(row["succ_pct"], 100 / 3) and math.isclose(row["exec_pct"], 100 / 3)
    assert row["cf"] == 4.0 and math.isnan(row["pk_conf"])
    md = markdown(
        {
            "command": "x",
            "date": "d",
            "machine": "m",
            "wall_s": 1.0,
            "tasks": ["cup"],
            "seeds": 1,
            "rows": [row],
        }  # fmt: skip
    )
    assert "| full | easy | 3 | 2 | 5.000 |" in md and "| – |" in md


def test_one_task_one_config_end_to_end(tmp_path):
    out = tmp_path / "bench"
    assert main(["--tasks", "cup", "--seeds", "1", "--configs", "noebm", "--out", str(out)]) == 0
    doc = json.loads(out.with_suffix(".json").read_text())
    assert [r["name"] for r in doc["rows"]] == ["noebm", "noebm"]
    assert doc["rows"][1]["tier"] == "easy" and len(doc["runs"]) == 1
    run = doc["runs"][0]
    assert run["task"] == "cup" and run["config"] == "noebm"
    if run["planned"]:  # a plan came out: it was checked and executed
        assert run["traj_delta_rad"] > 0 and "final_pos_err_m" in run
    assert out.with_suffix(".md").read_text().startswith("# Paper tables")
