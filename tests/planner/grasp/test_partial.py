"""Partial clouds (planner.grasp.partial): what table-top depth views see of an object."""

import numpy as np

from planner.grasp.partial import view_cloud, visible


def cube(n_side: int = 60, half: float = 0.03):
    """Dense points and outward normals on the faces of a cube of side 2 * half [m]."""
    g = np.linspace(-half, half, n_side)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    pts, nrm = [], []
    for axis in range(3):
        for s in (-1.0, 1.0):
            p = np.zeros((len(u), 3))
            p[:, axis] = s * half
            p[:, (axis + 1) % 3], p[:, (axis + 2) % 3] = u, v
            n = np.zeros_like(p)
            n[:, axis] = s
            pts.append(p)
            nrm.append(n)
    return np.concatenate(pts), np.concatenate(nrm)


def test_a_camera_above_and_to_one_side_sees_the_faces_turned_to_it_only():
    P, N = cube()
    eye, target = np.array([0.5, 0.0, 0.5]), np.zeros(3)
    mask, z = visible(P, N, eye, target)
    seen_normals = {tuple(n) for n in N[mask]}
    assert seen_normals == {(1.0, 0.0, 0.0), (0.0, 0.0, 1.0)}
    # of the faces it looks at, it sees (nearly) all, and their depth is the distance
    top = N[:, 2] == 1.0
    assert mask[top].mean() > 0.95
    assert np.all(z[mask] > 0.6) and np.all(z[mask] < 0.8)


def test_an_occluded_point_is_not_seen():
    """Two parallel plates facing the camera: the far one hides behind the near one."""
    g = np.linspace(-0.02, 0.02, 40)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    near = np.stack([u, v, np.full_like(u, 0.01)], 1)
    far = np.stack([u, v, np.full_like(u, -0.01)], 1)
    P = np.concatenate([near, far])
    N = np.tile([0.0, 0.0, 1.0], (len(P), 1))
    mask, _ = visible(P, N, np.array([0.0, 0.0, 0.8]), np.zeros(3))
    assert mask[: len(near)].mean() > 0.9 and mask[len(near) :].mean() < 0.05


def test_views_never_see_the_face_the_object_stands_on_and_are_seeded():
    P, N = cube()
    a = view_cloud(P, N, 2, np.random.default_rng(3))
    b = view_cloud(P, N, 2, np.random.default_rng(3))
    c = view_cloud(P, N, 2, np.random.default_rng(4))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    one = view_cloud(P, N, 1, np.random.default_rng(3), noise=False)
    both = view_cloud(P, N, 2, np.random.default_rng(3), noise=False)
    assert both[:, 2].min() > -0.03 + 0.0019  # nothing of the bottom face, nor within 2 mm of it
    assert 0.1 * len(P) < len(one) < 0.5 * len(P) and len(a) > len(one)
    # without noise the points are the surface's; with it, about 1.3 mm at 0.85 m along rays
    assert np.abs(np.abs(one).max(1) - 0.03).max() < 1e-9
    noisy = view_cloud(P, N, 1, np.random.default_rng(3))
    off = np.abs(np.abs(noisy).max(1) - 0.03)
    assert 0.0005 < np.median(off) < 0.002
