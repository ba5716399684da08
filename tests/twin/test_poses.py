"""twin.poses, the one rotation and pose module: round trips and MuJoCo agreement."""

import math

import mujoco
import numpy as np
import pytest

from twin.poses import (
    T_to_pose,
    axis_angle_to_mat,
    axis_angle_to_quat,
    mat_to_quat,
    pose_to_T,
    quat_mul,
    quat_to_mat,
    quat_to_rotvec,
    rot_about,
    rot_angle,
    rot_between,
    rot_err,
    rotvec,
    xyzw,
)

RNG = np.random.default_rng(7)


def _quats(n):
    q = RNG.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _same_rotation(q1, q2, tol=1e-12):
    return min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max()) < tol


def test_quat_mat_round_trip():
    for q in _quats(200):
        R = quat_to_mat(q)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1)
        assert _same_rotation(mat_to_quat(R), q)
        assert np.allclose(quat_to_mat(mat_to_quat(R)), R, atol=1e-12)
        assert mat_to_quat(R, positive_w=True)[0] >= 0
        assert np.allclose(quat_to_mat(3.0 * q), R, atol=1e-12)  # normalised first


def test_half_turn_and_identity():
    assert np.allclose(mat_to_quat(np.eye(3)), [1, 0, 0, 0])
    R = np.diag([1.0, -1.0, -1.0])  # half turn about x
    assert _same_rotation(mat_to_quat(R), np.array([0.0, 1.0, 0.0, 0.0]))
    assert math.isclose(rot_angle(R), math.pi, abs_tol=1e-12)


def test_axis_angle_and_rotation_vector():
    for _ in range(200):
        axis = RNG.normal(size=3)
        angle = RNG.uniform(-math.pi, math.pi)
        q = axis_angle_to_quat(3 * axis, angle)  # axis normalised
        u = axis / np.linalg.norm(axis)
        assert np.allclose(q, [math.cos(angle / 2), *(math.sin(angle / 2) * u)], atol=1e-15)
        R = axis_angle_to_mat(axis, angle)
        assert np.allclose(R @ u, u, atol=1e-12)
        assert math.isclose(rot_angle(R), abs(angle), abs_tol=1e-9)
        assert np.allclose(rotvec(R), angle * u, atol=1e-9)
        assert np.allclose(quat_to_rotvec(q), angle * u, atol=1e-12)
    assert np.allclose(rotvec(axis_angle_to_mat([0, 0, 1], 1e-7)), [0, 0, 1e-7], atol=1e-18)


def test_composition_matches_matrix_product():
    for a, b in zip(_quats(100), _quats(100)):
        assert np.allclose(quat_to_mat(quat_mul(a, b)), quat_to_mat(a) @ quat_to_mat(b), atol=1e-12)
    qa = axis_angle_to_quat([0, 0, 1], 0.3)
    assert np.allclose(quat_mul(qa, qa), axis_angle_to_quat([0, 0, 1], 0.6), atol=1e-15)


def test_rot_err_takes_R_to_the_target():
    for a, b in zip(_quats(50), _quats(50)):
        Ra, Rb = quat_to_mat(a), quat_to_mat(b)
        v = rot_err(Ra, Rb)
        n = np.linalg.norm(v)
        assert np.allclose(axis_angle_to_mat(v / n, n) @ Rb, Ra, atol=1e-9)


def test_pose_round_trip_and_xyzw():
    for q in _quats(20):
        p = RNG.normal(size=3)
        T = pose_to_T(p, q)
        p2, q2 = T_to_pose(T)
        assert np.allclose(p2, p) and _same_rotation(q2, q)
    assert np.array_equal(xyzw([1, 2, 3, 4]), [2, 3, 4, 1])
    assert np.array_equal(xyzw(np.arange(8.0).reshape(2, 4))[1], [5, 6, 7, 4])


def test_rot_about_batch_matches_mujoco():
    axis = RNG.normal(size=3)
    axis /= np.linalg.norm(axis)
    th = RNG.uniform(-7, 7, size=64)
    R = rot_about(axis, th)
    assert R.shape == (64, 3, 3)
    for Ri, t in zip(R, th):
        q = np.zeros(4)
        mujoco.mju_axisAngle2Quat(q, axis, t)
        m = np.zeros(9)
        mujoco.mju_quat2Mat(m, q)
        assert np.allclose(Ri, m.reshape(3, 3), atol=1e-12)


@pytest.mark.parametrize("case", ["random", "same", "opposite"])
def test_rot_between_batch(case):
    a = RNG.normal(size=(40, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    a[0] = [1.0, 0.0, 0.0]  # the opposite case's fallback axis
    b = {"random": RNG.normal(size=(40, 3)), "same": a.copy(), "opposite": -a}[case]
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    R = rot_between(a, b)
    assert np.allclose(np.einsum("nij,nj->ni", R, a), b, atol=1e-12)
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    if case == "random":  # the smallest rotation: about a x b by the angle between them
        for Ri, ai, bi in zip(R, a, b):
            ang = math.acos(np.clip(ai @ bi, -1, 1))
            assert np.allclose(Ri, axis_angle_to_mat(np.cross(ai, bi), ang), atol=1e-9)
