"""A pick under a ceiling: the filter and the motion take it out the way the gripper came in."""

import numpy as np

from planner.api import PlanConfig, Planner
from planner.handoff import MotionConfig, pre_poses

TASK = "mjcf/tasks/suite/suite_medium_03.xml"  # a t_brick under a ceiling, open at one side


def test_pre_poses_extract_backs_off_along_the_approach_just_off_the_support():
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]  # approach (grasp z) along world +x
    T[:3, 3] = [0.1, 0.4, 0.05]
    cfg = MotionConfig()
    pp = pre_poses({"pk": T, "ho": T, "rg": T, "pl": T}, cfg)
    np.testing.assert_allclose(
        pp["extract"][:3, 3], [0.1 - cfg.pregrasp_offset, 0.4, 0.05 + cfg.extract_lift]
    )
    assert [float(L[2, 3]) for L in pp["short_lifts"]] == [
        0.05 + h for h in sorted(cfg.lift_heights, reverse=True)
    ]


def test_a_pick_under_a_ceiling_is_extracted_and_planned():
    res = Planner(TASK).run(PlanConfig(seed=0))
    assert res.ok, res.reason
    seg = res.plan.scores["segments"]
    lift = seg.get("left lift", "") + seg.get("right lift", "")
    # the straight lift hits the ceiling: the plan leaves along the approach or lifts less
    assert "extract" in lift or "cm" in lift, seg
