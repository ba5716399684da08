"""Analytic IK: exactness, branch codes, singularities, unreachable poses, bad input."""

import numpy as np
import pytest

from planner.kinematics import (
    BRANCH_SIGNS,
    Q_MAX,
    Q_MIN,
    AnalyticIK,
    fk_dh_np,
    ik_analytic,
    pose_residual_np,
)
from planner.kinematics.data import beyond_reach_poses, random_joints
from planner.kinematics.limits import wrap_np


def _poses(seed, n):
    q = random_joints(np.random.default_rng(seed), n)
    return q, fk_dh_np(q)


def test_fk_of_every_returned_branch_reproduces_the_pose():
    q, T = _poses(10, 3000)
    res = ik_analytic(T, q)
    assert res.q.shape == (3000, 8, 6) and res.ok.shape == (3000, 8)
    assert res.ok.any(axis=1).all()
    assert res.ok.mean() > 0.8
    Tq = fk_dh_np(res.q)
    err = np.abs(Tq - T[:, None])[res.ok].max()
    assert err < 1e-9
    # the sampled configuration is one of the branches (up to 2*pi)
    d = np.abs(wrap_np(res.q - q[:, None])).max(axis=-1)
    assert (np.where(res.ok, d, np.inf).min(axis=1) < 1e-7).all()


def test_branch_code_signs():
    q, T = _poses(11, 2000)
    res = ik_analytic(T, np.zeros_like(q))
    sw, se = BRANCH_SIGNS[:, 1], BRANCH_SIGNS[:, 2]
    q5, q3 = wrap_np(res.q[..., 4]), res.q[..., 2]
    assert np.all((np.sign(q5) == sw) | ~res.ok | (np.abs(q5) < 1e-12))
    assert np.all((np.sign(q3) == se) | ~res.ok | (np.abs(q3) < 1e-12))
    # shoulder branches: the two q1 of one pose differ by 2 acos(d4 / r) (wrapped)
    assert np.all(np.abs(wrap_np(res.q[:, 0, 0] - res.q[:, 4, 0])) > 0)


def test_branches_stable_under_small_pose_changes():
    rng = np.random.default_rng(12)
    q, T = _poses(12, 2000)
    res = ik_analytic(T, q)
    dq = 1e-6 * rng.normal(size=q.shape)
    res2 = ik_analytic(fk_dh_np(q + dq), res.q[:, 0])  # reference: the previous solution
    # away from singularities: wrist sin q5, elbow sin q3 and shoulder margin all clear
    clear = res.ok & res2.ok
    clear &= np.abs(np.sin(res.q[..., 4])) > 0.05
    clear &= np.abs(np.sin(res.q[..., 2])) > 0.05
    p05 = T[:, :3, 3] - 0.11655 * T[:, :3, 2]
    clear &= (np.hypot(p05[:, 0], p05[:, 1]) > 0.2)[:, None]
    assert clear.mean() > 0.5
    step = np.abs(wrap_np(res2.q - res.q)).max(axis=-1)
    assert step[clear].max() < 1e-3  # every branch moved a little, none swapped


def test_angles_nearest_reference_within_ranges():
    q, T = _poses(13, 500)
    q_ref = np.clip(
        q + np.random.default_rng(0).choice([-2 * np.pi, 0, 2 * np.pi], q.shape), Q_MIN, Q_MAX
    )
    res = ik_analytic(T, q_ref)
    assert np.all(res.q >= Q_MIN) and np.all(res.q <= Q_MAX)
    d = np.abs(res.q - q_ref[:, None])
    # no 2*pi-equivalent within the range is nearer to the reference
    for shift in (-2 * np.pi, 2 * np.pi):
        alt = res.q + shift
        inside = (alt >= Q_MIN) & (alt <= Q_MAX)
        assert np.all(~inside | (np.abs(alt - q_ref[:, None]) >= d - 1e-12))


@pytest.mark.parametrize(
    "q",
    [
        [0.3, -1.1, 0.9, 0.4, 0.0, 0.2],  # wrist singularity, sin q5 = 0
        [0.3, -1.1, 0.9, 0.4, np.pi, 0.2],  # wrist singularity, flipped
        [0.3, -1.1, 0.0, 0.4, 1.2, 0.2],  # elbow stretched
        [0.3, -np.pi / 2, 0.0, np.pi / 2, 0.7, 0.1],  # shoulder + elbow singular
        [0.0, -np.pi / 2, 0.0, np.pi / 2, 0.0, 0.0],  # all three at once
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ],
)
def test_exact_singular_poses_give_finite_solutions(q):
    q = np.asarray([q])
    T = fk_dh_np(q)
    res = ik_analytic(T, q)
    assert np.isfinite(res.q).all()
    assert res.ok.any()
    dp, dr = pose_residual_np(fk_dh_np(res.q), T[:, None])
    # acos at exactly +-1 loses half the digits (sqrt(eps) ~ 1e-8), hence 1e-7 here
    assert dp[res.ok].max() < 1e-7 and dr[res.ok].max() < 1e-7


def test_unreachable_poses_have_no_solution():
    T = beyond_reach_poses(np.random.default_rng(14), 200)
    assert not ik_analytic(T).ok.any()
    far = np.eye(4)[None].copy()
    far[0, :3, 3] = [3.0, 0.0, 0.5]
    inside = np.eye(4)[None].copy()  # wrist centre on the base axis: |p05_xy| < d4
    inside[0, :3, 3] = [0.0, 0.0, 0.5 + 0.11655]
    for P in (far, inside):
        res = ik_analytic(P)
        assert not res.ok.any() and np.isfinite(res.q).all()


def test_mounted_analytic_ik_uses_the_grasp_offset():
    Tfg = np.eye(4)
    Tfg[:3, 3] = [0.0, 0.0, 0.2]
    q, T = _poses(15, 100)
    res = AnalyticIK(Tfg).solve(T @ Tfg, q)
    assert res.ok.any(axis=1).all()
    np.testing.assert_allclose(
        fk_dh_np(res.q)[res.ok], np.repeat(T[:, None], 8, 1)[res.ok], atol=1e-9
    )


def _bad(kind):
    T = fk_dh_np(np.zeros((2, 6)))
    if kind == "nan":
        T[1, 0, 3] = np.nan
    elif kind == "ortho":
        T[0, :3, :3] *= 1.1
    elif kind == "shape":
        T = T[:, :3]
    elif kind == "reflection":
        T[0, :3, 0] *= -1
    return T


@pytest.mark.parametrize(
    "kind, match",
    [
        ("nan", "NaN"),
        ("ortho", "orthonormal"),
        ("shape", r"shape \(B, 4, 4\)"),
        ("reflection", "det"),
    ],
)
def test_bad_pose_raises(kind, match):
    with pytest.raises(ValueError, match=match):
        ik_analytic(_bad(kind))


def test_bad_reference_raises():
    T = fk_dh_np(np.zeros((2, 6)))
    with pytest.raises(ValueError, match=r"q_ref must have shape \(B, 6\)"):
        ik_analytic(T, np.zeros((2, 5)))
    with pytest.raises(ValueError, match="batch size"):
        ik_analytic(T, np.zeros((3, 6)))
