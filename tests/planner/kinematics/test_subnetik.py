"""SubnetIK: the committed checkpoint, its floor, shapes, ranges, gradients, bad input."""

import numpy as np
import pytest
import torch

from planner.kinematics import (
    DEFAULT_CHECKPOINT,
    Q_MAX,
    Q_MIN,
    SubnetIK,
    fk_dh_np,
    ik_analytic,
)
from planner.kinematics.data import beyond_reach_poses, random_joints
from planner.kinematics.evaluate import best_by_fk, oracle_metrics
from planner.kinematics.limits import wrap_np


@pytest.fixture(scope="module")
def ik():
    torch.set_num_threads(1)
    return SubnetIK.load()


def _reachable(seed, n):
    q = random_joints(np.random.default_rng(seed), n)
    return q, fk_dh_np(q)


def test_checkpoint_is_small_and_documents_itself(ik):
    assert DEFAULT_CHECKPOINT.stat().st_size <= 10e6
    assert {"seed", "steps", "wall_s"} <= set(ik.meta)


def test_checkpoint_floor_oracle_succ_on_fixed_reachable_poses(ik):
    q, T = _reachable(100, 200)
    m = oracle_metrics(ik, T, np.zeros((200, 6)))
    assert m["succ_10mm_pct"] >= 90.0, m
    r = oracle_metrics(ik, T, np.zeros((200, 6)), refine_steps=3)
    assert r["succ_10mm_pct"] >= m["succ_10mm_pct"] and r["orient_err_deg"] < m["orient_err_deg"]


def test_outputs_shapes_ranges_and_nearest_to_q_cur(ik):
    q, T = _reachable(101, 300)
    q_cur = random_joints(np.random.default_rng(0), 300)
    with torch.no_grad():
        res = ik.solve(torch.as_tensor(T, dtype=torch.float32), torch.as_tensor(q_cur).float())
    assert res.q.shape == (300, 8, 6) and res.valid.shape == (300, 8) and res.reach.shape == (300,)
    qn = res.q.double().numpy()
    assert np.all(qn >= Q_MIN - 1e-6) and np.all(qn <= Q_MAX + 1e-6)
    d = np.abs(qn - q_cur[:, None])
    for shift in (-2 * np.pi, 2 * np.pi):  # no in-range 2*pi-equivalent is nearer to q_cur
        alt = qn + shift
        inside = (alt >= Q_MIN) & (alt <= Q_MAX)
        assert np.all(~inside | (np.abs(alt - q_cur[:, None]) >= d - 1e-5))
    assert ((res.valid >= 0) & (res.valid <= 1)).all()


def test_hypothesis_j_follows_analytic_branch_j(ik):
    q, T = _reachable(102, 500)
    an = ik_analytic(T, np.zeros((500, 6)))
    with torch.no_grad():
        res = ik.solve(torch.as_tensor(T, dtype=torch.float32), torch.zeros(500, 6))
    err = np.abs(wrap_np(res.q.double().numpy() - an.q))[..., :3].max(-1)  # arm joints
    assert np.median(err[an.ok]) < 0.05
    assert (res.valid.numpy()[an.ok] > 0.5).mean() > 0.9


def test_reachability_score_separates_reachable_from_beyond_reach(ik):
    _, T = _reachable(103, 200)
    U = beyond_reach_poses(np.random.default_rng(104), 200)
    with torch.no_grad():
        r_in = ik.solve(torch.as_tensor(T).float(), torch.zeros(200, 6)).reach
        r_out = ik.solve(torch.as_tensor(U).float(), torch.zeros(200, 6)).reach
    assert (r_in > 0.5).float().mean() > 0.9 and (r_out < 0.5).float().mean() > 0.8


def _pose_from_params(x):
    """(B, 6) [rotation vector, translation] -> (B, 4, 4), differentiable (Rodrigues)."""
    w, t = x[:, :3], x[:, 3:]
    th = torch.linalg.vector_norm(w, dim=-1, keepdim=True)[..., None]
    K = torch.zeros(len(x), 3, 3, dtype=x.dtype)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K = K - K.transpose(1, 2)
    Kn = K / th
    R = torch.eye(3, dtype=x.dtype) + torch.sin(th) * Kn + (1 - torch.cos(th)) * Kn @ Kn
    bottom = torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=x.dtype).expand(len(x), 1, 4)
    return torch.cat([torch.cat([R, t[..., None]], -1), bottom], 1)


@pytest.mark.parametrize("refine_steps", [0, 2])
def test_gradient_wrt_pose_matches_finite_differences(ik, refine_steps):
    ik64 = SubnetIK.load().to(torch.float64)
    x = torch.tensor(
        [
            [0.3, -0.8, 0.5, 0.4, 0.5, 0.6],
            [1.2, 0.4, -0.3, -0.7, 0.2, 0.3],
            [0.2, 2.4, 0.1, 1.9, 0.4, 0.5],
        ],
        dtype=torch.float64,
    )  # last: unreachable
    q_cur = torch.zeros(3, 6, dtype=torch.float64)

    def f(x):
        r = ik64.solve(_pose_from_params(x), q_cur, refine_steps=refine_steps)
        return r.q, r.valid, r.reach

    x.requires_grad_(True)
    assert torch.autograd.gradcheck(f, (x,), eps=1e-6, atol=1e-5, rtol=1e-4)


def test_unreachable_poses_give_finite_outputs_and_gradients(ik):
    U = torch.as_tensor(beyond_reach_poses(np.random.default_rng(105), 50)).float()
    U.requires_grad_(True)
    res = ik.solve(U, torch.zeros(50, 6))
    res.q.sum().backward()
    assert torch.isfinite(res.q).all() and torch.isfinite(U.grad).all()
    assert U.grad.abs().sum() > 0


def test_oracle_selection_picks_the_best_hypothesis():
    q, T = _reachable(106, 10)
    cand = np.repeat(q[:, None], 3, 1) + np.array([0.1, 0.0, 0.2])[None, :, None]
    b = best_by_fk(cand, T)
    assert (b.index == 1).all() and b.pos_err.max() < 1e-9


def _T():
    return torch.as_tensor(fk_dh_np(np.zeros((2, 6))), dtype=torch.float32)


@pytest.mark.parametrize(
    "T, q_cur, match",
    [
        (_T()[:, :3], torch.zeros(2, 6), r"T_base_grasp must have shape \(B, 4, 4\)"),
        (
            _T().index_put((torch.tensor([0]),), torch.full((4, 4), float("nan"))),
            torch.zeros(2, 6),
            "NaN",
        ),
        (
            _T()
            * torch.tensor([1.0, 1.0, 1.0, 1.0])
            .diag()
            .mul(1.2)
            .add(torch.diag(torch.tensor([0.0, 0.0, 0.0, -0.2]))),
            torch.zeros(2, 6),
            "orthonormal",
        ),
        (_T(), torch.zeros(2, 5), r"q_cur must have shape \(B, 6\)"),
        (_T(), torch.zeros(3, 6), "batch size"),
        (_T(), torch.full((2, 6), float("nan")), "q_cur has NaN"),
        (_T(), torch.full((2, 6), 7.0), "outside the UR12e joint ranges"),
    ],
)
def test_bad_input_raises_value_error(ik, T, q_cur, match):
    with pytest.raises(ValueError, match=match):
        ik.solve(T, q_cur)


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="make train-ik"):
        SubnetIK.load(tmp_path / "nope.pt")


def test_grasp_offset_is_applied_before_the_network(ik):
    q, T = _reachable(107, 50)
    Tfg = np.eye(4)
    Tfg[:3, 3] = [0.0, 0.01, 0.18]
    mounted = SubnetIK.load(T_flange_grasp=Tfg)
    with torch.no_grad():
        a = ik.solve(torch.as_tensor(T).float(), torch.zeros(50, 6)).q
        b = mounted.solve(torch.as_tensor(T @ Tfg).float(), torch.zeros(50, 6)).q
    assert torch.allclose(a, b, atol=1e-4)
