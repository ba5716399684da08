"""The held-object limit (MotionConfig.held_use_max, planner.motion.held): every 2 ms sample of
every segment in which an arm holds the object keeps the object's load on its grip within
the bound, and the slowed segments stay free and within the joint limits."""

import numpy as np
import pytest

from planner.grip import GripModel, HeldObject, held_load
from planner.handoff import FAST_HELD_USE
from planner.motion import MotionConfig, SequencePlanner, build_plan
from planner.motion.held import held_phases, slowed
from planner.motion.timing import sample_ratios, time_jerk
from planner.motion.verify import verify_plan
from planner.plan import Phase
from tests.planner.motion.tuples import fixed_tuple
from twin.pointcloud import perceive
from twin.scene import build_scene

#: a bound between the T-brick's use at rest on its way to the handover (0.063) and its
#: unlimited fast-profile peak (0.077): the fast preset's own FAST_HELD_USE (0.5) is not
#: reached on the built-in tasks, so the test asks for a tighter one to make the limit act
LIMIT = 0.07


@pytest.fixture(scope="module")
def plans():
    scene = build_scene("t_brick")
    P = perceive(scene).P_object
    key = fixed_tuple("t_brick")
    out = {}
    for name, use in (("limited", LIMIT), ("unlimited", None)):
        sp = SequencePlanner(scene, P, MotionConfig.fast(held_use_max=use))
        res = sp.plan(key)
        out[name] = (build_plan(scene, key, res), res, sp)
    return scene, out


def _held_uses(plan, sp, limit):
    """(peak use, bound) of each held phase at every 2 ms sample."""
    from planner.motion.held import HeldLimit

    hl = HeldLimit(sp, limit)
    rows = []
    for i, h in held_phases(plan.phases, sp._grips):
        ph = plan.phases[i]
        use = hl.load(ph.q[h.arm], h.arm, h)["use"]
        assert len(use) == len(ph.t)  # every sample
        rows.append((float(use.max()), hl.bound(ph, h), ph.name))
    return rows


def test_the_fast_preset_has_a_held_limit_and_the_default_none():
    assert MotionConfig.fast().held_use_max == FAST_HELD_USE == 0.5
    assert MotionConfig().held_use_max is None


def test_every_held_sample_is_within_the_limit_and_not_without_it(plans):
    scene, out = plans
    plan, res, sp = out["limited"]
    rows = _held_uses(plan, sp, LIMIT)
    assert rows
    for peak, bound, name in rows:
        assert peak <= bound + 1e-9, (name, peak, bound)
    assert "held limit" in res.planners and "->" in res.planners["held limit"], res.planners
    # mutation: the same tuple without the limit loads the grip past it
    plain, _, sp0 = out["unlimited"]
    rows0 = _held_uses(plain, sp0, LIMIT)
    assert any(peak > bound + 1e-3 for peak, bound, _ in rows0), rows0
    assert plan.duration > plain.duration
    # the slowed plan is still free at every sample and within the joint limits
    ver = verify_plan(plan, scene, accel_limits=sp.amax)
    assert ver.collision_free, ver.collisions[:3]
    assert ver.ok, ver.limit_violations[:3]
    for ph in plan.phases:
        for a in ph.arms if ph.is_motion else ():
            tr = type("T", (), {"t": ph.t, "q": ph.q[a], "qd": ph.qd[a]})
            v, acc, j = sample_ratios(tr, sp.vmax, sp.amax, sp.jmax)
            assert v <= 1 + 1e-9 and acc <= 1 + 1e-6 and j <= 1 + 1e-6, (ph.name, v, acc, j)


def test_a_slowed_phase_keeps_its_path_and_divides_its_accelerations_by_k_squared():
    vmax, amax, jmax = np.full(6, 2.0), np.full(6, 5.0), np.full(6, 50.0)
    q0, q1 = np.zeros(6), np.r_[1.0, -0.5, 0.8, 0.2, 0.0, 0.3]
    tr = time_jerk(np.array([q0, q1]), vmax, amax, jmax)
    ph = Phase(name="m", kind="move", arms=("left",), t=tr.t)
    ph.q["left"], ph.qd["left"] = tr.q, tr.qd
    k = 1.5
    s = slowed(ph, k)
    assert s.duration == pytest.approx(k * ph.duration, abs=0.002)
    np.testing.assert_array_equal(s.q["left"][[0, -1]], tr.q[[0, -1]])
    u = (q1 - q0) / np.linalg.norm(q1 - q0)  # still on the straight joint line
    off = (s.q["left"] - q0) - ((s.q["left"] - q0) @ u)[:, None] * u
    assert np.abs(off).max() < 1e-9
    r0 = np.array(sample_ratios(tr, vmax, amax, jmax))
    r1 = np.array(sample_ratios(type("T", (), {"t": s.t, "q": s.q["left"], "qd": s.qd["left"]}),
                                vmax, amax, jmax))  # fmt: skip
    assert r1[0] <= r0[0] / k * 1.01 and r1[1] <= r0[1] / k**2 * 1.05, (r0, r1)
    assert r1[2] <= 1.0, (r0, r1)


def test_the_load_of_an_object_at_rest_is_its_weight_on_the_pads():
    grip = GripModel(force_n=10.0, mu=1.0, mu_torsion=0.005)
    T = np.eye(4)  # closing axis x horizontal: the weight lies in the pads' plane
    obj = HeldObject(mass=0.5, com=np.array([0.0, 0.0, 0.05]), inertia=np.eye(3) * 1e-3,
                     patch=np.zeros(3), lever=0.01)  # fmt: skip
    L = held_load(np.repeat(T[None], 5, 0), 0.002, obj, grip)
    np.testing.assert_allclose(L["sliding"], 0.5 * 9.81 / 20.0)
    np.testing.assert_allclose(L["torsion"], 0.0, atol=1e-12)  # the weight through the axis
    side = HeldObject(mass=0.5, com=np.array([0.0, 0.04, 0.0]), inertia=np.eye(3) * 1e-3,
                      patch=np.zeros(3), lever=0.01)  # fmt: skip
    L = held_load(np.repeat(T[None], 5, 0), 0.002, side, grip)
    np.testing.assert_allclose(L["torsion"], 0.5 * 9.81 * 0.04 / (2 * 10.0 * (0.005 + 0.01)))
