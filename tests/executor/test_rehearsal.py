"""The physics rehearsal (executor.rehearse): a planned tuple executed in a headless copy of
the twin before it is chosen. A plan that loses its object there is ranked down; with every
tuple losing it the planner gives no plan and says why, instead of a plan that drops."""

import numpy as np
import pytest

from executor.rehearse import Rehearser
from planner.api import EXIT_REHEARSAL, PlanConfig, Planner
from planner.plan import plan_task
from twin.sim import Twin


@pytest.fixture(scope="module")
def cup():
    planner = Planner("cup")
    res = planner.run(PlanConfig(seed=0))
    assert res.ok, res.reason
    return planner, res.plan


def weak_grip_twin(plan, force_n: float = 0.5) -> Twin:
    """The plan's twin with grippers that squeeze at force_n instead of their 100 N: the
    captured state of a grip that cannot hold the object (a cup of about 0.2 kg)."""
    tw = Twin(plan_task(plan))
    for ix in tw.scene.arms.values():
        lo, hi = tw.model.actuator_forcerange[ix.act_gripper]
        tw.model.actuator_forcerange[ix.act_gripper] = (max(lo, -force_n), min(hi, force_n))
    return tw


def test_a_plan_that_executes_passes_its_rehearsal_the_same_way_twice(cup):
    _, plan = cup
    rehearse = Rehearser()
    a, b = rehearse(plan), rehearse(plan)
    assert a.ok and a.reason == "" and not a.dropped, a.reason
    assert a.final_pos_err_m < 0.02 and a.final_pos_err_m == b.final_pos_err_m
    assert a.final_angle_err_deg == b.final_angle_err_deg


def test_the_rehearsal_rejects_a_plan_that_loses_its_object(cup):
    _, plan = cup
    r = Rehearser(weak_grip_twin(plan))(plan)
    assert not r.ok and r.reason and "\n" not in r.reason
    assert r.dropped or "closed on nothing" in r.reason or "from its target" in r.reason


def test_with_every_tuple_failing_its_rehearsal_there_is_no_plan_and_one_line_why(cup):
    planner, plan = cup
    res = planner.run(PlanConfig(seed=0, rehearse=2), rehearse=Rehearser(weak_grip_twin(plan)))
    assert not res.ok and res.exit_code == EXIT_REHEARSAL
    assert len(res.rehearsed_out) == 2 and len({a.tuple_rank for a in res.rehearsed_out}) == 2
    assert res.reason.startswith("2 planned tuples failed their rehearsal")
    assert "\n" not in res.reason


def test_a_rehearsed_plan_records_its_rehearsal(cup):
    planner, _ = cup
    res = planner.run(PlanConfig(seed=0), rehearse=Rehearser())
    assert res.ok, res.reason
    r = res.plan.scores["rehearsal"]
    assert r["ok"] and r["rejected"] == 0 and np.isfinite(r["final_pos_err_mm"])


def test_the_rehearsal_watches_the_object_in_each_hand(cup):
    """A grasp that holds keeps the object within a few millimetres and degrees in the hand
    (1.5 mm and 0.7 deg for the cup: the place's touch down and the opening pads); a
    grip that cannot hold it shows the slip in the hold it happened in, named by its grip."""
    from twin.holds import SLIP_DEG, SLIP_MM

    _, plan = cup
    good = Rehearser()(plan)
    grips = [ph.name for ph in plan.phases if ph.kind == "grip"]
    assert [h["grip"] for h in good.holds] == grips
    assert all(h["drift_mm"] < SLIP_MM / 2 and h["drift_deg"] < SLIP_DEG / 2 for h in good.holds)
    assert good.slip is None and "slip" not in good.reason
    weak = Rehearser(weak_grip_twin(plan, force_n=2.0))(plan)
    assert not weak.ok and weak.slip is not None
    assert weak.slip["drift_mm"] >= SLIP_MM or weak.slip["drift_deg"] >= SLIP_DEG
    assert weak.slip["grip"] in grips and f"in the hand of '{weak.slip['grip']}'" in weak.reason
    assert "\n" not in weak.reason
