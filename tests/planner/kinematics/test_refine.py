"""FK refinement: convergence, closest pose for unreachable targets, gradients."""

import numpy as np
import torch

from planner.kinematics import fk_dh_np, fk_dh_torch, fk_refine, pose_errors
from planner.kinematics.data import beyond_reach_poses, random_joints


def test_refine_converges_from_a_perturbed_start():
    q = random_joints(np.random.default_rng(20), 500)
    T = torch.as_tensor(fk_dh_np(q))
    q0 = torch.as_tensor(q) + 0.03 * torch.randn(500, 6, dtype=torch.float64)
    dp0, _ = pose_errors(fk_dh_torch(q0), T)
    dp, dr = pose_errors(fk_dh_torch(fk_refine(q0, T, steps=6)), T)
    assert dp0.median() > 1e-2
    assert (dp < 1e-4).float().mean() > 0.99 and dr.median() < 1e-5


def test_refine_does_not_diverge_on_unreachable_targets():
    T = torch.as_tensor(beyond_reach_poses(np.random.default_rng(21), 50))
    q0 = torch.as_tensor(random_joints(np.random.default_rng(22), 50))
    dp0, _ = pose_errors(fk_dh_torch(q0), T)
    q = fk_refine(q0, T, steps=10)
    dp, _ = pose_errors(fk_dh_torch(q), T)
    assert torch.isfinite(q).all()
    assert (dp <= dp0 + 1e-9).float().mean() > 0.9


def test_refine_gradient_matches_finite_differences():
    q = random_joints(np.random.default_rng(23), 3)
    T = torch.as_tensor(fk_dh_np(q))
    q0 = torch.as_tensor(q) + 0.05
    p = T[:, :3, 3].clone().requires_grad_(True)

    def f(p):
        Tp = torch.cat([torch.cat([T[:, :3, :3], p[..., None]], -1), T[:, 3:]], 1)
        return fk_refine(q0, Tp, steps=2)

    assert torch.autograd.gradcheck(f, (p,), eps=1e-6, atol=1e-5)
