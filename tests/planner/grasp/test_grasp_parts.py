"""Grasp data pieces: representation, labels, physics, metrics, and a tiny training run."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from planner.grasp import representation as rep
from planner.grasp.labels import REASONS, GraspLabeler, antipodal_candidates
from planner.grasp.metrics import auroc, coverage
from planner.grasp.objects import FAMILIES, make_object
from planner.grasp.physics import PhysicsChecker


def _box_grasp(half_x: float, depth: float = 0.19) -> np.ndarray:
    """Top-down grasp of a box centred at the origin, closing along x, TCP at the centre."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach -z (down), closing +x
    T[2, 3] = depth
    return T


@pytest.mark.parametrize("offset", [0.0, 0.19])
def test_pose_round_trip_and_orthonormal(offset):
    g = torch.Generator().manual_seed(0)
    x = torch.randn(50, rep.D, generator=g)
    c = torch.tensor([0.01, 0.0, -0.02])
    T = rep.to_pose(x, 0.2, c, offset)
    R = T[:, :3, :3]
    assert torch.allclose(R.transpose(1, 2) @ R, torch.eye(3).expand(50, 3, 3), atol=1e-5)
    assert torch.allclose(torch.linalg.det(R), torch.ones(50), atol=1e-5)
    x2 = rep.from_pose(T, 0.2, c, offset)
    assert torch.allclose(rep.to_pose(x2, 0.2, c, offset), T, atol=1e-5)
    # x encodes the point `offset` along the approach axis
    assert torch.allclose(x2[:, :3] * 0.2 + c, T[:, :3, 3] + offset * T[:, :3, 2], atol=1e-5)
    Tf = rep.flip_about_approach(T)
    assert torch.allclose(Tf[:, :3, 2], T[:, :3, 2]) and torch.allclose(Tf[:, :3, 0], -T[:, :3, 0])


def test_families_build_and_fit_the_stroke():
    for k, fam in enumerate(FAMILIES):
        obj = make_object(fam, 100 + k)
        assert obj.extents.min() < 0.14, fam
        p, n = obj.sample_surface(300, np.random.default_rng(k))
        assert p.shape == (300, 3) and np.allclose(np.linalg.norm(n, axis=1), 1, atol=1e-6)
        assert not obj.inside(p, margin=1e-3).any()  # surface points are not buried


def test_labels_on_a_box():
    from planner.grasp.objects import ConvexPart, finalize

    c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    box = finalize("box", "box", [ConvexPart.from_vertices(c * [0.03, 0.04, 0.05])], 0.3)
    lab = GraspLabeler(box)
    good = _box_grasp(0.03)
    L = lab.label(good[None])
    assert L.ok[0], REASONS[L.reason[0]]
    assert abs(L.width_contact[0] - 0.06) < 0.003 and L.contact_area[0] > 0.9
    far = good.copy()
    far[0, 3] = 0.2  # beside the box: pads close on nothing
    buried = good.copy()
    buried[2, 3] = 0.15  # 4 cm deeper: the palm enters the box top
    L2 = lab.label(np.stack([far, buried]))
    assert REASONS[L2.reason[0]] == "miss"
    assert REASONS[L2.reason[1]] == "collision"
    pen, miss = lab.penetration_miss(np.stack([good, far, buried]))
    assert list(pen) == [False, False, True] and list(miss) == [False, True, False]


def test_line_occupancy_marks_the_bins_inside_each_interval():
    """The labels' bin occupancy (binary search + running sum) equals comparing every bin
    centre with every interval: empty, unbounded (+-inf), ties on a bin centre, several
    intervals per line."""
    from planner.grasp.labels import _occupancy

    rng = np.random.default_rng(3)
    xb = np.arange(-20, 21) * 0.001
    s_in = rng.choice(np.r_[xb, rng.uniform(-0.03, 0.03, 60), -np.inf, np.inf], (7, 5, 4))
    s_out = s_in + rng.choice([-0.002, 0.0, 0.0005, 0.001, 0.004, 0.03, np.inf], s_in.shape)
    valid = s_in <= s_out
    valid[0, 0] = False
    want = (
        valid[:, :, None]
        & (s_in[:, :, None] <= xb[None, None, :, None])
        & (xb[None, None, :, None] <= s_out[:, :, None])
    ).any(-1)
    got = _occupancy(s_in, s_out, valid, xb)
    assert got.shape == want.shape and want.any() and not want.all()
    np.testing.assert_array_equal(got, want)


def test_geometric_positives_hold_in_physics():
    obj = make_object("cylinder", 7)
    rng = np.random.default_rng(0)
    T = antipodal_candidates(obj, 200, rng)
    L = GraspLabeler(obj).label(T)
    i = np.flatnonzero(L.ok)[:2]
    assert len(i) == 2
    res = PhysicsChecker(obj).check(T[i], L.width_pre[i])
    assert all(r.ok for r in res), res
    # an open gripper beside the object drops it
    T_far = T[i[:1]].copy()
    T_far[:, :3, 3] += T_far[:, :3, 0] * 0.2
    assert not PhysicsChecker(obj).check(T_far, [0.14])[0].ok


def test_auroc_and_coverage():
    assert auroc(np.array([0.1, 0.4, 0.35, 0.8]), np.array([0, 0, 1, 1])) == 0.75
    assert auroc(np.array([1.0, 1.0]), np.array([0, 1])) == 0.5
    T = np.tile(np.eye(4), (3, 1, 1))
    T[1, 0, 3] = 0.05
    S = np.eye(4)[None].copy()
    S[0, :3, :3] = np.diag([-1.0, -1.0, 1.0])  # finger swap: the same grasp
    assert coverage(T, S) == 2 / 3
    # 15 deg about the TCP (0.19 m out): the origin swings 5 cm, the TCP stays put
    a = np.radians(15.0)
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    tcp = np.array([0.0, 0.0, 0.19])
    R = np.eye(4)
    R[:3, :3], R[:3, 3] = Ry, tcp - Ry @ tcp
    assert coverage(np.eye(4)[None], R[None]) == 0.0
    assert coverage(np.eye(4)[None], R[None], at=0.19) == 1.0
    R[:3, :3] = Ry @ Ry  # 30 deg: outside 20 deg wherever it is measured
    assert coverage(np.eye(4)[None], R[None], at=0.19) == 0.0


def test_tiny_training_lowers_loss():
    from planner.grasp.networks import NetConfig, NoisePredictor
    from planner.grasp.scheduler import DDPMScheduler

    torch.manual_seed(0)
    obj = make_object("box", 3)
    rng = np.random.default_rng(0)
    cloud, _ = obj.sample_surface(256, rng)
    T = antipodal_candidates(obj, 300, rng)
    T = T[GraspLabeler(obj).label(T).ok][:64]
    cfg = NetConfig(n_points=128, n_keys=64, width=64)
    net = NoisePredictor(cfg, 10)
    sch = DDPMScheduler.cosine(10)
    x0 = rep.from_pose(torch.from_numpy(T).float(), 0.2)[None]
    P = torch.from_numpy(cloud[:128]).float()[None] / 0.1
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    g = torch.Generator().manual_seed(1)
    t_eval = torch.randint(1, 11, (1, len(T)), generator=g)
    e_eval = torch.randn(x0.shape, generator=g)

    def loss_eval():
        with torch.no_grad():
            return float(
                (
                    (net(sch.q_sample(x0, t_eval, e_eval), t_eval, net.encode(P)) - e_eval) ** 2
                ).mean()
            )

    before = loss_eval()
    for _ in range(20):
        t = torch.randint(1, 11, (1, len(T)), generator=g)
        e = torch.randn(x0.shape, generator=g)
        loss = ((net(sch.q_sample(x0, t, e), t, net.encode(P)) - e) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss_eval() < 0.8 * before
