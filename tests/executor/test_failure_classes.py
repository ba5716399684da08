"""Execution failures classified by what happened to the object (executor.metrics
.failure_class): the abort's phase by its stage, or for a completed run where the object
was released against where it ended."""

import numpy as np
import pytest

from executor.metrics import FAILURE_CLASSES, failure_class, run_metrics
from executor.run import Result, Snapshot
from planner.plan import Phase, Plan

GOAL = (np.array([0.3, 0.6, 0.04]), np.array([1.0, 0.0, 0.0, 0.0]))


def _plan() -> Plan:
    grip = {"kind": "grip", "width": 0.05, "force": 100.0}
    phases = [
        Phase("left grip (pick)", arms=("left",), stage="pick", **grip),
        Phase("right grip (regrasp)", arms=("right",), stage="regrasp", **grip),
        Phase("left release (handover)", "release", ("left",), width=0.07, stage="handover"),
        Phase("right release (place)", "release", ("right",), width=0.07, stage="place"),
    ]
    return Plan("t", "h", 0, {}, {}, {}, {}, phases)


def _result(ok=True, reason="completed", phase="", final=GOAL, released=None) -> Result:
    res = Result(ok=ok, reason=reason, abort_phase=phase, target=GOAL)
    res.object_final = final
    if released is not None:
        res.snapshots = [Snapshot("place", 0.0, {}, {}, released)]
    return res


def _moved(dx: float):
    return (GOAL[0] + np.array([dx, 0.0, 0.0]), GOAL[1])


@pytest.mark.parametrize(
    "res, expected",
    [
        (_result(), ""),
        (_result(False, "tracking error of 'left' 0.051 rad > 0.05 rad", "x"), "tracking abort"),
        (
            _result(
                False,
                "gripper of 'left' closed on nothing in 'left grip (pick)' (width 0 mm)",
                "left grip (pick)",
            ),
            "missed at the pick",
        ),  # fmt: skip
        (
            _result(
                False,
                "gripper of 'right' closed on nothing in 'right grip (regrasp)'",
                "right grip (regrasp)",
            ),
            "lost before the handover",
        ),  # fmt: skip
        (_result(False, "gripper of left did not finish 'x' in time", "x"), "other abort"),
        (
            _result(
                False,
                "object dropped by 'right' (gripper no longer holds it)",
                "left release (handover)",
            ),
            "dropped at the handover",
        ),  # fmt: skip
        (_result(final=_moved(0.3), released=GOAL), "tipped after the release"),
        (_result(final=_moved(0.3), released=_moved(0.28)), "slipped in the hand"),
    ],
)
def test_each_failure_has_its_class(res, expected):
    assert failure_class(_plan(), res) == expected
    assert expected == "" or expected in FAILURE_CLASSES


def test_run_metrics_carry_the_class():
    m = run_metrics(_plan(), _result(final=_moved(0.3), released=GOAL))
    assert m["failure"] == "tipped after the release" and not m["exec_success"]


@pytest.mark.parametrize(
    "reason, cls",
    [
        ("no feasible tuple: no pick grasp is good enough: of the 467 most clear", "no pick grasp"),
        ("no feasible tuple: the pick is blocked on every side by init_leg1", "no pick grasp"),
        ("no feasible tuple: no place grasp is good enough: of the 11", "no place grasp"),
        ("no feasible tuple: the target at (0.52, 0.20, 0.13) m is in reach but not its approach",
         "no place grasp"),
        ("no feasible tuple: the grippers overlap on the object in 43360 of 43360 pick/place",
         "no room for the handover"),
        ("no feasible tuple: the object at (-0.22, 0.58, 0.02) m is out of reach of either arm",
         "out of reach"),
        ("no feasible tuple among 200: lost per filter pk_collision 182, pl_collision 10",
         "no pick grasp"),
        ("no feasible tuple among 200: lost per filter pl_ik 150, pk_collision 10", "out of reach"),
        ("no feasible tuple: lost per filter ho_collision 120", "no room for the handover"),
        ("motion: key pose 'rg': right: all 8 IK branches are in collision", "IK in motion"),
        ("motion: segment 'pre-pick': found no path (4 tries", "motion without a path"),
        ("motion: segment 'left lift': straight move collides (robot-scene: init_stand_plate",
         "motion collision"),
        ("motion: segment 'right approach place': samples exceed the limits", "motion limits"),
        ("rehearsal: 3 planned tuples failed their rehearsal in the twin's physics; first: "
         "object dropped at the handover", "rehearsal failed"),
        ("no feasible tuple: no place grasp is free for either arm: of 1282 grasps sampled "
         "densely ...; every strategy (handover, one arm, placement) ends with this place, so "
         "none found a plan (a rarer grasp than these may exist): give it room there",
         "end not graspable"),
        ("no feasible tuple", "no feasible tuple"),
        ("something new", "other"),
    ],
)  # fmt: skip
def test_a_run_without_a_plan_is_classed_by_what_ended_it(reason, cls):
    from executor.metrics import PLAN_FAILURE_CLASSES, plan_failure_class

    assert plan_failure_class(reason) == cls and cls in PLAN_FAILURE_CLASSES
