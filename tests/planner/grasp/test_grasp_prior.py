"""Grasp prior: committed checkpoints, sampling quality on task objects, gradients, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from planner.grasp import Discriminator, GraspPrior, from_trimesh_parts, sample_ranked
from planner.grasp.labels import GraspLabeler


@pytest.fixture(scope="module")
def prior() -> GraspPrior:
    torch.set_num_threads(1)
    return GraspPrior.load()


@pytest.fixture(scope="module")
def disc() -> Discriminator:
    return Discriminator.load()


def _task_object(name: str):
    from twin.task import load_task

    task = load_task(name)
    obj = from_trimesh_parts(name, task.object_parts(), task.object_mass)
    cloud, _ = obj.sample_surface(2048, np.random.default_rng(0))
    return obj, cloud


def test_checkpoints_load(prior, disc):
    assert prior.scheduler.T == 10
    assert 0.01 < prior.t_scale < 0.5 and prior.tcp_offset in (0.0, 0.19)
    n = sum(p.numel() for p in prior.net.parameters())
    assert n > 10_000 and all(torch.isfinite(p).all() for p in prior.net.parameters())
    assert disc.n_points > 0
    assert 0.0 < prior.noise_scale <= 1.0 and prior.refine_steps >= 0  # sampling defaults


@pytest.mark.parametrize("name", ["cup", "t_brick"])
def test_samples_touch_without_penetrating(prior, disc, name):
    obj, cloud = _task_object(name)
    T = prior.sample(cloud, 200, seed=0)
    assert T.shape == (200, 4, 4)
    R = T[:, :3, :3]
    assert np.allclose(R.transpose(0, 2, 1) @ R, np.eye(3), atol=1e-4)
    conf = disc.score(cloud, T)
    assert conf.shape == (200,) and ((conf >= 0) & (conf <= 1)).all()
    pen, miss = GraspLabeler(obj).penetration_miss(T)
    good = ~pen & ~miss
    # the sampler's output as it comes (checkpoint defaults, no ranking): >= 80 % good
    assert good.mean() >= 0.8, f"{name}: only {good.mean():.2f} of the samples are good"
    # ranked by the discriminator (the top 50 of 200) they are better still
    top = np.argsort(-conf)[:50]
    assert good[top].mean() >= max(0.9, good.mean()), f"{name}: top-50 {good[top].mean():.2f}"


def test_refine_steps_tighten_the_samples(prior):
    obj, cloud = _task_object("t_brick")
    lab = GraspLabeler(obj)
    plain = prior.sample(cloud, 100, seed=2, refine_steps=0)
    refined = prior.sample(cloud, 100, seed=2, refine_steps=10)
    assert np.allclose(plain, prior.sample(cloud, 100, seed=2, refine_steps=0))
    good = [float(np.mean(~np.logical_or(*lab.penetration_miss(T)))) for T in (plain, refined)]
    assert good[1] > good[0], good
    with pytest.raises(ValueError, match="refine_steps"):
        prior.sample(cloud, 4, refine_steps=-1)


def test_sample_ranked(prior, disc):
    _, cloud = _task_object("t_brick")
    T, conf = sample_ranked(cloud, 20, seed=1, prior=prior, disc=disc)
    assert T.shape == (20, 4, 4) and conf.shape == (20,)
    assert np.all(np.diff(conf) <= 0)


def test_sampling_is_seeded(prior):
    _, cloud = _task_object("t_brick")
    a = prior.sample(cloud, 16, seed=3)
    b = prior.sample(cloud, 16, seed=3)
    c = prior.sample(cloud, 16, seed=4)
    assert np.allclose(a, b) and not np.allclose(a, c)


def test_eps_is_differentiable_wrt_noisy_grasp(prior):
    _, cloud = _task_object("cup")
    feats = prior.encode(cloud)
    x = torch.randn(5, prior.dim, dtype=torch.float64)
    net64 = prior.net.double()
    try:
        feats64 = prior.encode(cloud)

        def f(x):
            return (prior.eps(x, 4, feats64) ** 2).sum()

        x.requires_grad_(True)
        (g,) = torch.autograd.grad(f(x), x)
        assert g.shape == x.shape and torch.isfinite(g).all() and g.abs().sum() > 0
        # central finite differences on a few coordinates
        h = 1e-6
        for i, j in [(0, 0), (2, 4), (4, 8)]:
            e = torch.zeros_like(x)
            e[i, j] = h
            fd = (f(x.detach() + e) - f(x.detach() - e)) / (2 * h)
            assert torch.isclose(g[i, j], fd, rtol=1e-4, atol=1e-6), (i, j, g[i, j], fd)
    finally:
        net64.float()
    # float path: grad flows through eps and to_pose for the guided sampler
    xt = torch.randn(7, prior.dim, requires_grad=True)
    T = prior.to_pose(xt - prior.eps(xt, 2, feats), feats)
    T[:, :3, 3].sum().backward()
    assert torch.isfinite(xt.grad).all() and xt.grad.abs().sum() > 0


def test_scheduler_terms(prior):
    s = prior.scheduler
    assert s.timesteps == list(range(10, 0, -1))
    assert torch.all(s.alpha_bar[1:] < s.alpha_bar[:-1])
    assert torch.allclose(s.alpha_bar[1:], torch.cumprod(s.alpha[1:], 0))
    assert s.sigma[1] == 0 and (s.sigma[2:] > 0).all()
    assert s.alpha_bar[-1] < 1e-3


@pytest.mark.parametrize(
    ("cloud", "match"),
    [
        (np.zeros((0, 3)), "empty"),
        (np.full((200, 3), np.nan), "NaN"),
        (np.random.default_rng(0).normal(size=(63, 3)), "at least 64"),
        (np.zeros((100, 2)), r"shape \(N, 3\)"),
    ],
)
def test_bad_clouds_raise(prior, disc, cloud, match):
    with pytest.raises(ValueError, match=match):
        prior.sample(cloud, 4)
    with pytest.raises(ValueError, match=match):
        prior.encode(cloud)
    with pytest.raises(ValueError, match=match):
        disc.score(cloud, np.eye(4)[None])


def test_bad_grasps_raise(disc):
    cloud = np.random.default_rng(0).normal(size=(100, 3)) * 0.05
    with pytest.raises(ValueError, match="4x4"):
        disc.score(cloud, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        disc.score(cloud, np.full((2, 4, 4), np.nan))
