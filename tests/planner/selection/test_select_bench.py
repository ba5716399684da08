"""The selection benchmark's rows: one name per mode and task group, whatever the tiers,
with the load and the stolen CPU beside every timing."""

import json
import math

from benchmarks.selection import LoadMeter, main, row_name, summarize


def test_rows_of_several_groups_have_names_a_reader_cannot_mistake():
    run = {"time_s": 1.0, "smooth_mean": 6.0, "smooth_chosen": 5.0, "cf": 10, "feasible": True,
           "load_avg": 1.5, "steal_ms_per_s": 20.0}  # fmt: skip
    rows = [summarize("full", [run]), summarize("full", [run], "hard"),
            summarize("scene", [run], "hard")]  # fmt: skip
    assert [r["name"] for r in rows] == ["full / built-in", "full / suite hard",
                                         "scene / suite hard"]  # fmt: skip
    assert [(r["mode"], r["tier"], r["set"]) for r in rows] == [
        ("full", "built-in", "built-in"), ("full", "hard", "suite"), ("scene", "hard", "suite")
    ]  # fmt: skip
    assert rows[0]["load_avg"] == 1.5 and rows[0]["steal_ms_per_s"] == 20.0
    assert row_name("noebm", "builtin") == "noebm / built-in"


def test_the_load_meter_counts_stolen_time_per_second_of_wall_time():
    t = iter([0.0, 2.0])
    m = LoadMeter(clock=lambda: next(t))
    m.s0, m.read = 10.0, lambda: 10.5
    out = m.done()
    assert out["steal_ms_per_s"] == 250.0 and out["load_avg"] >= 0.0


def test_one_small_bench_writes_named_rows_with_the_load(tmp_path):
    out = tmp_path / "sb"
    assert main(["--tasks", "cup", "--seeds", "1", "--modes", "scene", "--no-baseline",
                 "--out", str(out)]) == 0  # fmt: skip
    doc = json.loads(out.with_suffix(".json").read_text())
    assert [r["name"] for r in doc["rows"]] == ["scene / built-in"]
    (run,) = doc["runs"]
    assert run["load_avg"] >= 0.0 and math.isfinite(run["steal_ms_per_s"] or 0.0)
    assert "| scene / built-in |" in out.with_suffix(".md").read_text()
