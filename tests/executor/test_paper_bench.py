"""The paper-table benchmark: aggregation rules and one real end-to-end row."""

import json
import math

from benchmarks.paper import METRICS, aggregate, main, markdown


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
    args = ["--tasks", "t_brick", "--seeds", "1", "--configs", "full", "--out", str(out)]
    assert main(args) == 0
    doc = json.loads(out.with_suffix(".json").read_text())
    assert [r["name"] for r in doc["rows"]] == ["full", "full"]
    assert doc["rows"][1]["tier"] == "medium" and len(doc["runs"]) == 1
    run = doc["runs"][0]
    assert run["task"] == "t_brick" and run["config"] == "full" and run["cf"] > 0
    # seed 0 plans (results/bench.json): the plan was verified and replayed in physics
    assert run["planned"], run["note"]
    assert run["traj_delta_rad"] > 0 and 0 <= run["pk_ca_pct"] <= 100
    assert run["succ_pct"] in (0.0, 100.0) and "final_pos_err_m" in run
    ok = run["final_pos_err_m"] <= 0.02 and run["final_angle_err_deg"] <= 15.0
    assert (run["exec_pct"] == 100.0) == (ok and not run["dropped"])
    assert out.with_suffix(".md").read_text().startswith("# Paper tables")


def test_blocked_straight_retreat_falls_back_to_the_free_move(tmp_path):
    # t_brick, ho, seed 3: the receiving arm's straight retreat after the place is blocked
    # (its wrist within clearance of the gripper); the plan leaves by the free move instead
    out = tmp_path / "bench"
    args = ["--tasks", "t_brick", "--configs", "ho", "--first-seed", "3", "--seeds", "1"]
    assert main([*args, "--out", str(out)]) == 0
    run = json.loads(out.with_suffix(".json").read_text())["runs"][0]
    assert run["planned"] and run["succ_pct"] == 100.0, run["note"]


def test_the_named_configurations_mean_what_the_command_lines_run():
    """`sim` is make sim's configuration (the PlanConfig defaults and the executor's
    rehearsal); a row named `scene` hands over, as when its committed rows were measured;
    scene settings apply to the scene mode only."""
    import pytest

    from benchmarks.paper import parse_config
    from planner.api import PlanConfig

    sim, default = parse_config("sim"), PlanConfig()
    assert (sim.mode, sim.strategy_used, sim.alternatives, sim.rehearse) == (
        default.mode, default.strategy_used, default.alternatives, 3
    )  # fmt: skip
    assert parse_config("scene").strategy_used == "handover"
    assert parse_config("scene").alternatives == 0 and parse_config("scene").rehearse == 0
    tuned = parse_config("sim:w_stability=0.5")
    assert tuned.sampler_config(4).scene.w_stability == 0.5 and tuned.alternatives == 9
    assert tuned.sampler_config(4).seed == 4 and tuned.strategy_used == "auto"
    with pytest.raises(ValueError, match="setting of the scene mode"):
        parse_config("full:w_stability=1")
    with pytest.raises(ValueError, match="unknown setting 'speed'"):
        parse_config("sim:speed=2")
    # a motion flag on top of the profile
    fast, plain = parse_config("sim:profile=fast"), parse_config("sim:profile=fast,stagger=0")
    assert fast.motion.stagger and not plain.motion.stagger and plain.motion.blend
    assert not parse_config("sim").motion.stagger
    with pytest.raises(ValueError, match="stagger must be 0 or 1"):
        parse_config("sim:stagger=2")
