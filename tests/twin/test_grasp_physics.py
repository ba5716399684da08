"""Friction-only grasps (no weld) hold through lift, a 90 deg wrist turn and a 10 s hold."""

import pytest
from grasp_scripts import grasp_cup, grasp_t_brick, pick_and_hold


@pytest.mark.parametrize("task,grasp", [("cup", grasp_cup), ("t_brick", grasp_t_brick)])
def test_grasp_holds(task, grasp):
    tw, slip_m, slip_deg = pick_and_hold(task, grasp, hold_s=10.0)
    assert tw.object_pose()[2, 3] > 0.15, "object was not lifted"
    assert slip_m < 0.005, f"{task}: slipped {slip_m * 1000:.2f} mm"
    assert slip_deg < 5.0, f"{task}: rotated {slip_deg:.2f} deg in the grasp"
    assert tw.gripper_width("left") > 0.02  # squeezing the object, not closed on nothing
