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


def test_object_set_on_a_thin_stand_plate_rests_there():
    """A bottle lying on a suite stand's 12 mm plate (suite_easy_12's target), set down in 36
    poses (3 heights within its contact margin x 12 turns about the vertical): it settles
    where it was put. With multi-point convex collision on, one step of a 43 mm deep
    plate contact launched it at 1.3 m/s (twin.sim.DISABLE_FLAGS)."""
    from pathlib import Path

    import numpy as np

    from twin.sim import Twin
    from twin.task import load_task

    repo = Path(__file__).resolve().parents[2]
    task = load_task(repo / "mjcf/tasks/suite/suite_easy_12.xml")
    tw = Twin(task)
    a = tw.scene.object_dof
    v_max = deepest = 0.0
    for dz in (-0.0008, -0.0004, 0.0):
        for rot in np.linspace(0, 2 * np.pi, 12, endpoint=False):
            c, s = np.cos(rot), np.sin(rot)
            T = task.T_world_object_target.copy()
            T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T[:3, :3]
            T[2, 3] += dz
            tw.reset()
            tw.set_object_pose(T)
            for _ in range(100):
                tw.step()
                v_max = max(v_max, float(np.linalg.norm(tw.data.qvel[a : a + 3])))
                deepest = min([deepest] + [c.dist for c in tw.data.contact[: tw.data.ncon]])
    assert v_max < 0.1, f"object launched at {v_max:.2f} m/s"
    assert deepest > -0.003, f"a contact {-deepest * 1000:.1f} mm deep"
