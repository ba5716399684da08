"""Planning energies: autograd matches finite differences; h() keeps the object consistent."""

import numpy as np
import pytest
import torch

from planner.kinematics import SubnetIK
from planner.selection import energies as E
from planner.selection.context import build_context
from planner.selection.tuple import inv_T, pose_from_vec, regrasp_pose, vec_from_pose


@pytest.fixture(scope="module")
def ctx64():
    return build_context("t_brick").to(torch.float64)


@pytest.fixture(scope="module")
def ik64():
    return SubnetIK.load().to(torch.float64)


def _rand_pose_vec(rng, centre, n):
    p = centre + rng.uniform(-0.08, 0.08, (n, 3))
    return np.concatenate([p, rng.normal(size=(n, 3)), rng.normal(size=(n, 3))], 1)


def _batch(ctx, v_pk, v_pl, v_ho):
    """World PK/PL/HO pose vectors -> KeyPoseBatch (object-frame grasps derived)."""
    pk, pl, ho = pose_from_vec(v_pk), pose_from_vec(v_pl), pose_from_vec(v_ho)
    G_pk, G_pl = inv_T(ctx.T_init) @ pk, inv_T(ctx.T_target) @ pl
    rg = regrasp_pose(pk, ho, pl, ctx.T_init, ctx.T_target)
    return E.KeyPoseBatch(G_pk, G_pl, pk, ho, rg, pl)


def _inputs(ctx, seed=0, n=3):
    rng = np.random.default_rng(seed)
    c0, c1 = ctx.T_init[:3, 3].numpy(), ctx.T_target[:3, 3].numpy()
    v_pk = _rand_pose_vec(rng, c0 + [0, 0, 0.2], n)
    v_pl = _rand_pose_vec(rng, c1 + [0, -0.1, 0.15], n)
    v_ho = _rand_pose_vec(rng, ctx.ho_center.numpy() + [0, 0, 0.15], n)
    return [torch.tensor(v, dtype=torch.float64, requires_grad=True) for v in (v_pk, v_pl, v_ho)]


def _check_fd(fn, inputs, eps=1e-6, rtol=2e-3, atol=2e-6):
    out = fn(*inputs).sum()
    grads = torch.autograd.grad(out, inputs, allow_unused=True)
    for x, g in zip(inputs, grads, strict=True):
        g = torch.zeros_like(x) if g is None else g
        for i in range(x.shape[0]):
            for j in range(x.shape[1]):
                with torch.no_grad():
                    x[i, j] += eps
                    fp = fn(*inputs).sum().item()
                    x[i, j] -= 2 * eps
                    fm = fn(*inputs).sum().item()
                    x[i, j] += eps
                fd = (fp - fm) / (2 * eps)
                assert abs(fd - g[i, j].item()) <= atol + rtol * abs(fd), (i, j, fd, g[i, j])


P = E.EnergyParams(softmin_tau=0.01)


@pytest.mark.parametrize(
    "term",
    ["grasp_collision", "handover_region", "handover_orientation", "handover_collision", "regrasp"],
)
def test_energy_gradient_matches_finite_differences(ctx64, term):
    fn = getattr(E, term)
    inputs = _inputs(ctx64, seed=1)
    # place some poses where the term is active
    with torch.no_grad():
        if term in ("grasp_collision", "handover_collision"):
            inputs[0][:, 2] = ctx64.T_init[2, 3] - 0.17  # grippers reach into the table
            inputs[2][:, 2] = 0.05
        if term == "regrasp":  # the place grasp near the pick grasp on the object: overlap
            same = ctx64.T_target @ inv_T(ctx64.T_init) @ pose_from_vec(inputs[0])
            inputs[1][:] = vec_from_pose(same)
            inputs[1][:, :3] += 0.03
    value = fn(ctx64, _batch(ctx64, *inputs), P)
    assert torch.all(torch.isfinite(value))
    assert value.abs().sum() > 0, f"{term} inactive in the test poses"
    _check_fd(lambda a, b, c: fn(ctx64, _batch(ctx64, a, b, c), P), inputs)


def test_smoothness_gradient_matches_finite_differences(ctx64, ik64):
    inputs = _inputs(ctx64, seed=2, n=2)
    fn = lambda a, b, c: E.smoothness(ctx64, _batch(ctx64, a, b, c), P, ik64)  # noqa: E731
    assert torch.all(fn(*inputs) > 0)
    _check_fd(fn, inputs, eps=1e-6, rtol=1e-2, atol=1e-5)


def test_regrasp_pose_keeps_object_where_both_grippers_expect_it(ctx64):
    a, b, c = _inputs(ctx64, seed=3, n=4)
    bt = _batch(ctx64, a, b, c)
    # the object at handover, seen from the holding gripper (pick grasp) ...
    T_obj_ho = bt.ho @ inv_T(bt.G_pk)
    # ... is exactly where the receiving gripper at RG holds it with the place grasp
    torch.testing.assert_close(bt.rg @ inv_T(bt.G_pl), T_obj_ho, atol=1e-12, rtol=0)
    # and after placing, the object is at the target
    torch.testing.assert_close(bt.pl @ inv_T(bt.G_pl), ctx64.T_target.expand(4, 4, 4), atol=1e-12,
                               rtol=0)  # fmt: skip


def test_pose_vector_round_trip():
    rng = np.random.default_rng(0)
    v = torch.tensor(_rand_pose_vec(rng, np.zeros(3), 5))
    T = pose_from_vec(v)
    R = T[:, :3, :3]
    torch.testing.assert_close(R.transpose(1, 2) @ R, torch.eye(3, dtype=v.dtype).expand(5, 3, 3))
    torch.testing.assert_close(pose_from_vec(vec_from_pose(T)), T)


def test_object_penetration_costs_a_gripper_inside_the_object(ctx64):
    # T-brick: the bar spans x +-6 cm; fingers at the 10 cm sphere opening sit at x ~ +-5.5 cm
    G = torch.eye(4, dtype=torch.float64).repeat(3, 1, 1)
    G[0, 2, 3] = -0.17  # TCP 2 cm above the centre: the fingers reach down into the bar
    G[1, 2, 3] = 0.3  # far above the object, approaching away from it: nothing inside
    G[2, 2, 3] = -0.195  # TCP at the centre: fingers in the bar
    e = E.object_penetration(ctx64, G, P)
    assert e[0] > 0 and e[1] == 0 and e[2] > 0
    v = torch.tensor(vec_from_pose(G[[0, 2]]).numpy(), dtype=torch.float64, requires_grad=True)
    _check_fd(lambda x: E.object_penetration(ctx64, pose_from_vec(x), P), [v])
    # off by default (the paper's g_coll); on, it is part of grasp_collision
    a, b, c = _inputs(ctx64, seed=4)
    bt = _batch(ctx64, a, b, c)
    with_obj = E.grasp_collision(ctx64, bt, E.EnergyParams(softmin_tau=0.01, object_collision=True))
    expect = E.grasp_collision(ctx64, bt, P) + E.object_penetration(ctx64, bt.G_pk, P)
    expect = expect + E.object_penetration(ctx64, bt.G_pl, P)
    torch.testing.assert_close(with_obj, expect)
