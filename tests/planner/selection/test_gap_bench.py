"""The gap table's measurement (benchmarks.gap): the filter's pre-pose checks switched alone,
and the table's terms from the rows."""

from benchmarks.gap import PAPER_FULL, VARIANTS, markdown, run_one, summarize
from planner.api import Planner


def test_key_poses_only_never_finds_fewer_tuples_than_the_whole_filter():
    pl = Planner("t_brick")
    full, keys = (run_one(pl, 0, *VARIANTS[v]) for v in ("as built", "key poses only"))
    assert pl.selector.filter.check_pre_poses is False  # the last run's switch held
    assert keys["cf"] >= full["cf"] > 0 and full["succ"]
    assert sum(keys["lost"].values()) <= sum(full["lost"].values())


def test_rows_and_terms():
    runs = [{"cf": 10, "feasible": True, "succ": True, "lost": {"pk_collision": 150}},
            {"cf": 0, "feasible": False, "succ": False, "lost": {"pk_collision": 190,
                                                                 "pl_ik": 10}}]  # fmt: skip
    row = summarize(runs)
    assert row["cf"] == 5.0 and row["succ_pct"] == 50.0 and row["feasible_pct"] == 50.0
    assert list(row["lost"]) == ["pk_collision", "pl_ik"] and row["lost"]["pl_ik"] == 5.0
    doc = {"command": "python -m benchmarks.gap", "commit": "abc", "date": "d", "machine": "m",
           "rows": [row | {"group": "built-in", "variant": "as built"}],
           "terms": {"residual": {"cf": PAPER_FULL["cf"] - 5.0, "succ_pct": 13.3}}}  # fmt: skip
    md = markdown(doc)
    assert "| as built | built-in | 2 | 5.0 | 50 | 50.0 | pk_collision 170, pl_ik 5 |" in md
    assert "| residual | +101.0 | +13.3 |" in md
