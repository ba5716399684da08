"""Perfect-perception clouds: seeded, on the right surfaces, robots and object not in P_scene."""

import numpy as np
import trimesh

from twin.pointcloud import perceive
from twin.scene import build_scene


def test_clouds_are_seeded_and_consistent():
    scene = build_scene("t_brick")
    a, b, c = perceive(scene, seed=3), perceive(scene, seed=3), perceive(scene, seed=4)
    np.testing.assert_array_equal(a.P_scene, b.P_scene)
    np.testing.assert_array_equal(a.P_initial, b.P_initial)
    assert not np.array_equal(a.P_initial, c.P_initial)
    T0, T1 = scene.task.T_world_object_init, scene.task.T_world_object_target
    np.testing.assert_allclose(a.P_initial, a.P_object @ T0[:3, :3].T + T0[:3, 3])
    np.testing.assert_allclose(a.P_target, a.P_object @ T1[:3, :3].T + T1[:3, 3])


def test_object_points_lie_on_object_surface():
    scene = build_scene("cup")
    p = perceive(scene, n_object=512)
    mesh = scene.task.object_mesh()
    _, dist, _ = trimesh.proximity.closest_point(mesh, p.P_object)
    assert dist.max() < 1e-6


def test_scene_cloud_excludes_robots_and_object():
    scene = build_scene("bridge_brick")
    p = perceive(scene)
    # nothing above the shelf roof (0.45 m) except robots, which must be absent
    assert p.P_scene[:, 2].max() < 0.46
    # the table top is there, and nothing near the object centre
    assert np.isclose(p.P_scene[:, 2].max(initial=0, where=p.P_scene[:, 1] < 0.2), 0.0, atol=1e-9)
    c = scene.task.T_world_object_init[:3, 3]
    assert np.linalg.norm(p.P_scene - c, axis=1).min() > 0.01
    assert p.N_scene.shape == p.P_scene.shape
