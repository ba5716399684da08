"""twin.perceive_cameras: the object's pose from the simulated depth cameras (segmentation
against the cell without the object, fusion, registration) and the evaluation helpers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from twin.camera_section import DEFAULT_CAMERAS
from twin.perceive_cameras import (
    _home_data,
    estimate_object_pose,
    largest_cluster,
    model_points,
    object_symmetries,
    pose_errors,
    register,
    segment,
)
from twin.scene import build_scene
from twin.task import load_task


@pytest.fixture(scope="module")
def cup():
    return build_scene("cup")


@pytest.fixture(scope="module")
def cup_estimate(cup):
    return estimate_object_pose(cup, seed=0, data=_home_data(cup))


def test_cup_pose_from_noisy_cameras(cup, cup_estimate):
    T, fitness, clouds = est = cup_estimate
    e_pos, e_rot = pose_errors(T, cup.task.T_world_object_init)
    assert e_pos < 0.005 and e_rot < 3.0, (e_pos, e_rot)
    assert 0.9 < fitness <= 1.0
    assert set(clouds) == {"object", "front", "back"}
    assert len(clouds["object"]) > 1000
    assert est.free_space_violation < 0.02
    # the segmented cloud lies on the object (within the noise), nowhere else
    T0 = cup.task.T_world_object_init
    P = (clouds["object"] - T0[:3, 3]) @ T0[:3, :3]
    lo, hi = cup.task.object_mesh().bounds
    assert np.all((P > lo - 0.012) & (P < hi + 0.012))


def test_exact_depth_gives_the_exact_pose(cup):
    est = estimate_object_pose(cup, seed=0, noise=False)
    e_pos, e_rot = pose_errors(est.T_world_object, cup.task.T_world_object_init)
    assert e_pos < 0.001 and e_rot < 0.5, (e_pos, e_rot)


def test_segmentation_keeps_what_is_nearer_than_expected():
    cam = DEFAULT_CAMERAS[0]
    expected = np.full((40, 60), 1.0)
    depth = expected.copy()
    depth[10:20, 10:30] = 0.95  # a 5 cm thick thing in front of the background
    depth[30, 40] = 0.95  # a single noisy pixel: removed by the opening
    depth[25:28, 5:8] = 0.0  # no depth: never the object's
    m = segment(depth, expected, cam)
    assert m[10:20, 10:30].all() and m.sum() == 200


def test_largest_cluster_drops_the_stray_points():
    rng = np.random.default_rng(0)
    blob = rng.normal(0, 0.01, (500, 3))
    stray = rng.uniform(0.2, 0.4, (20, 3))
    out = largest_cluster(np.concatenate([blob, stray]))
    assert len(out) >= 480 and np.all(np.linalg.norm(out, axis=1) < 0.1)


def test_registration_recovers_a_random_pose_of_a_partial_cloud():
    task = load_task("t_brick")
    M, N = model_points(task)
    rng = np.random.default_rng(1)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=3).as_matrix()
    T[:3, 3] = [0.1, 0.5, 0.2]
    view = np.array([0.3, 1.0, 0.5])
    facing = (N @ T[:3, :3].T) @ (view - T[:3, 3]) > 0  # the half the view sees
    cloud = M[facing] @ T[:3, :3].T + T[:3, 3] + rng.normal(0, 0.001, (facing.sum(), 3))
    T_est, fit, rmse, _ = register(cloud, M, N, seed=0)
    sym = object_symmetries(task)
    e_pos, e_rot = pose_errors(T_est, T, sym)
    assert e_pos < 0.003 and e_rot < 2.0 and fit > 0.95, (e_pos, e_rot, fit)


def test_symmetries_and_errors_modulo_them():
    bar = object_symmetries(load_task("t_brick"))
    assert bar.axis is None
    T = np.eye(4)
    for S in bar.rotations:
        T2 = np.eye(4)
        T2[:3, :3] = S
        assert pose_errors(T2, T, bar)[1] < 1e-6
    # a rotation about a continuous axis costs nothing; tilting the axis does
    cyl = build_scene("suite_easy_00").task
    sym = object_symmetries(cyl)
    assert sym.axis is not None
    spin = np.eye(4)
    spin[:3, :3] = Rotation.from_rotvec(sym.axis * 1.0).as_matrix()
    assert pose_errors(spin, np.eye(4), sym)[1] < 0.5
    tilt = np.eye(4)
    perp = np.cross(sym.axis, [1.0, 0.0, 0.0])
    tilt[:3, :3] = Rotation.from_rotvec(perp / np.linalg.norm(perp) * np.radians(10)).as_matrix()
    assert 9.0 < pose_errors(tilt, np.eye(4), sym)[1] < 11.0


def test_the_estimate_is_seeded(cup, cup_estimate):
    again = estimate_object_pose(cup, seed=0)
    assert np.array_equal(again.T_world_object, cup_estimate.T_world_object)
    assert again.fitness == cup_estimate.fitness


def test_an_estimate_sunk_into_its_support_is_lifted_onto_it():
    """rest_on: a model 1 mm (and a tilted one, a corner 1 mm) inside a stand's plate is lifted
    by the least amount that takes it out, plus the clearance; one 8 mm inside (not a
    registration's slip) or clear of it is left as it is."""
    from twin.perceive_cameras import REST_CLEAR_M, rest_on

    # a plate, the box [-0.1, 0.1]^2 x [0, 0.02]: its six faces as (normals, offsets)
    n = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    plate = (n, np.array([0.1, 0.1, 0.1, 0.1, 0.02, 0.0]))
    g = np.linspace(-0.02, 0.02, 9)
    M = np.array([[x, y, z] for x in g for y in g for z in (0.0, 0.04)])  # a 4 cm cube's faces
    T = np.eye(4)
    T[2, 3] = 0.02 - 0.001
    T2, lift = rest_on(T, M, [plate])
    assert lift == pytest.approx(0.001 + REST_CLEAR_M, abs=1e-9)
    assert T2[2, 3] == pytest.approx(0.02 + REST_CLEAR_M, abs=1e-9)
    assert np.array_equal(T2[:3, :3], T[:3, :3]) and np.array_equal(T2[:2, 3], T[:2, 3])
    tilt = np.eye(4)
    tilt[:3, :3] = Rotation.from_euler("x", np.arcsin(0.001 / 0.02)).as_matrix()
    tilt[2, 3] = 0.02  # the bottom's lowest edge 1 mm into the plate
    _, lift = rest_on(tilt, M, [plate])
    assert lift == pytest.approx(0.001 + REST_CLEAR_M, abs=2e-5)
    deep = T.copy()
    deep[2, 3] = 0.02 - 0.008
    assert rest_on(deep, M, [plate]) == (deep, 0.0)
    clear = T.copy()
    clear[2, 3] = 0.021
    assert rest_on(clear, M, [plate]) == (clear, 0.0)


@pytest.mark.parametrize("name", ["suite_medium_03", "suite_medium_14"])
def test_a_partial_view_is_matched_only_to_the_faces_turned_to_its_camera(name):
    """Objects against a fixture or in a corner, seen on a quarter of their surface: matched
    to every model face, the coarse ICP slid the model toward the cameras (the cloud's points
    on the model's far faces) and no candidate came within 20 mm (25.4 mm / 105 deg and
    15.6 mm / 88 deg at seed 0 before the cloud's viewing rays were used)."""
    task = load_task(f"mjcf/tasks/suite/{name}.xml")
    est = estimate_object_pose(task, seed=0)
    sym = object_symmetries(task)
    e_pos, e_rot = pose_errors(est.T_world_object, task.T_world_object_init, sym)
    assert e_pos < 0.005 and e_rot < 3.0, (e_pos, e_rot)
