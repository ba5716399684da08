"""Friction-only grasps (no weld) hold through lift, a 90 deg wrist turn and a 10 s hold."""

import pytest

from tests.twin.grasp_scripts import grasp_cup, grasp_t_brick, pick_and_hold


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


#: suite_medium_19's seed-0 pick (scene mode at 2acae99): near top-down across one arm of
#: the mesh chevron (0.1 kg), T_world_grasp
MEDIUM_19_PICK = [
    [-0.83214, 0.54948, 0.07494, -0.34037],
    [0.55455, 0.82547, 0.10522, 0.47597],
    [-0.00405, 0.12911, -0.99162, 0.24785],
    [0.0, 0.0, 0.0, 1.0],
]


def test_a_grip_on_a_mesh_part_is_spread_over_the_pads_and_holds_through_a_lift():
    """The pads touch mesh parts through a grid of cells (twin.scene.grid_pad_contacts).
    With one convex contact point per pad and part, this 100 N grip on a 0.1 kg chevron sat
    at the friction limit at rest (|f_t| = 0.97 f_n summed over its 4 contacts) and a lift
    of 0.15 m in 0.6 s and back slid it 8 mm along the pads (the suite's handover drop)."""
    from pathlib import Path

    import mujoco
    import numpy as np

    from tests.twin.grasp_scripts import arm_ik, cartesian_move
    from twin.sim import Twin

    repo = Path(__file__).resolve().parents[2]
    tw = Twin(repo / "mjcf/tasks/suite/suite_medium_19.xml")
    m, d, arm = tw.model, tw.data, "left"
    G = np.array(MEDIUM_19_PICK)
    pre = G.copy()
    pre[:3, 3] -= 0.05 * G[:3, 2]
    tw.set_q(arm, arm_ik(tw, arm, pre, tw.get_q(arm)))
    tw.step(20)
    cartesian_move(tw, arm, pre, G, 0.3)
    tw.step(20)
    tw.gripper(arm, close=True)
    tw.step(150)
    T0 = np.linalg.inv(tw.grasp_pose(arm)) @ tw.object_pose()
    gripper = set(tw.scene.arms[arm].body_ids.tolist())
    fn = ft = 0.0
    n = 0
    f = np.zeros(6)
    for i in range(d.ncon):
        b = {m.geom_bodyid[d.contact[i].geom1], m.geom_bodyid[d.contact[i].geom2]}
        if tw.scene.object_body in b and b & gripper:
            mujoco.mj_contactForce(m, d, i, f)
            fn, ft, n = fn + f[0], ft + float(np.linalg.norm(f[1:3])), n + 1
    assert fn > 150, f"grip force {fn:.0f} N"
    assert ft < 0.7 * fn, f"at rest the grip needs {ft:.0f} N of friction for {fn:.0f} N"
    up = G.copy()
    up[2, 3] += 0.15
    cartesian_move(tw, arm, tw.grasp_pose(arm), up, 0.6)
    cartesian_move(tw, arm, up, G, 0.6)
    T1 = np.linalg.inv(tw.grasp_pose(arm)) @ tw.object_pose()
    slip = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))
    assert slip < 0.002, f"slid {slip * 1000:.1f} mm in the grip"
    assert n >= 8, f"the pads touch the chevron at {n} points"


@pytest.mark.parametrize("task", ["suite_hard_08", "suite_medium_08", "suite_medium_18"])
def test_a_mesh_part_resting_on_a_flat_face_stays_where_it_was_set(task):
    """A mesh wedge on its base on a bin's floor (and on a shelf, at medium_18's target)
    stands on the feet at its base's corners (twin.scene.hull_feet). With one convex contact
    point per part and fixture it rocked and crept 14-20 mm in 2 s (and medium_18's fell
    over, 179 deg): picked off its planned grasp, missed at the regrasp."""
    from pathlib import Path

    from executor.metrics import pose_error
    from twin.sim import Twin
    from twin.task import load_task

    repo = Path(__file__).resolve().parents[2]
    t = load_task(repo / f"mjcf/tasks/suite/{task}.xml")
    for T in (t.T_world_object_init, t.T_world_object_target):
        tw = Twin(t)
        tw.set_object_pose(T)
        tw.step(50)
        T0 = tw.object_pose()
        tw.step(1000)
        moved, turned = pose_error(T0, tw.object_pose())
        assert moved < 0.001 and turned < 0.5, (
            f"{task}: moved {moved * 1000:.1f} mm, {turned:.1f} deg"
        )


def test_feet_sit_inside_the_hull_at_the_corners_of_its_resting_facets():
    """twin.scene.foot_centres: each sphere lies inside the hull, touching a facet's plane,
    and a box gets one near each corner of each face (6 faces x 4)."""
    import numpy as np
    import trimesh

    from twin.scene import FOOT_RADIUS, foot_centres

    box = trimesh.creation.box(extents=[0.1, 0.06, 0.04])
    c = foot_centres(box)
    assert c.shape == (24, 3)
    hull = box.convex_hull
    d = (
        hull.face_normals @ c.T
        - np.einsum("ij,ij->i", hull.face_normals, hull.vertices[hull.faces[:, 0]])[:, None]
    )
    assert (d <= -FOOT_RADIUS + 1e-6).all(), "a foot sticks out of the hull"
    assert (np.abs(d + FOOT_RADIUS) < 1e-6).any(0).all(), "a foot touches no facet"
    # at the corners: inset by about its radius along each axis of the box
    assert np.allclose(np.abs(c), np.array([0.05, 0.03, 0.02]) - FOOT_RADIUS, atol=FOOT_RADIUS)
    tiny = trimesh.creation.box(extents=[0.005, 0.005, 0.005])  # facets below the rest area
    assert len(foot_centres(tiny)) == 0
