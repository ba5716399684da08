"""The opt-in fast motion profile (issue 28, `MotionConfig.fast()`): sourced limits and
blended sequences. Its cup plan is free at every 2 ms sample, within every joint's speed,
acceleration and jerk limit, shorter than the default's, and executes in the twin; the
default profile's plan does not change (no blend, every segment rest to rest)."""

import numpy as np
import pytest

from executor.replay import replay_plan
from executor.stream import ExecConfig
from planner.handoff import FAST_ACCEL, FAST_JERK
from planner.motion import MotionConfig, SequencePlanner, build_plan
from planner.motion.timing import Trajectory, sample_ratios, time_chain
from planner.motion.verify import verify_plan
from tests.planner.motion.tuples import fixed_tuple
from twin.cell import UR12E_VMAX
from twin.pointcloud import perceive
from twin.scene import build_scene


@pytest.fixture(scope="module")
def plans():
    """The cup's fixed tuple planned with the default, the fast and the default again (the
    last in the same process after the fast one)."""
    scene = build_scene("cup")
    P = perceive(scene).P_object
    key = fixed_tuple("cup")
    out = {}
    for name, cfg in (("default", MotionConfig()), ("fast", MotionConfig.fast()),
                      ("default again", MotionConfig())):  # fmt: skip
        sp = SequencePlanner(scene, P, cfg)
        res = sp.plan(key)
        out[name] = (build_plan(scene, key, res), res, sp)
    return scene, out


def _ratios(plan, sp):
    worst = np.zeros(3)
    for ph in plan.phases:
        if not ph.is_motion:
            continue
        for a in ph.arms:
            tr = Trajectory(ph.t, ph.q[a], ph.qd[a], np.zeros_like(ph.q[a]))
            worst = np.maximum(worst, sample_ratios(tr, sp.vmax, sp.amax, sp.jmax))
    return worst


def test_the_fast_profile_is_opt_in_and_names_its_figures():
    c, f = MotionConfig(), MotionConfig.fast()
    assert c.profile == "default" and not c.blend and c.accel_limits is None
    assert f.profile == "fast" and f.blend and f.cartesian_speed == 0.5
    np.testing.assert_array_equal(f.accel_limits, np.full(6, FAST_ACCEL))
    np.testing.assert_array_equal(f.jerk_limits, np.full(6, FAST_JERK))
    assert MotionConfig.fast(blend=False).blend is False  # a field overridden
    assert not c.same_as(f)


def test_the_fast_cup_plan_is_free_within_limits_shorter_and_blended(plans):
    scene, out = plans
    fast, res, sp = out["fast"]
    default = out["default"][0]
    np.testing.assert_array_equal(sp.amax, np.full(6, FAST_ACCEL))
    ver = verify_plan(fast, scene, accel_limits=sp.amax)
    assert ver.collision_free, ver.collisions[:3]
    assert ver.ok, ver.limit_violations[:3]
    v, a, j = _ratios(fast, sp)
    assert v <= 1 + 1e-9 and a <= 1 + 1e-6 and j <= 1 + 1e-6, (v, a, j)
    assert np.all(sp.vmax <= UR12E_VMAX)
    assert fast.duration < default.duration - 1.0, (fast.duration, default.duration)
    assert fast.metrics["dur_s"] < default.metrics["dur_s"]
    blends = [k for k in res.planners if k.startswith("blend")]
    assert blends and res.planners["profile"] == "fast", res.planners
    # a merged phase passes its inner waypoints moving: not every motion phase starts at rest
    merged = [ph for ph in fast.phases if ph.is_motion and " + " in ph.name]
    assert merged
    for ph in merged:
        for arm in ph.arms:
            speed = np.linalg.norm(ph.qd[arm], axis=1)
            assert speed[0] == 0 and speed[-1] == 0  # at rest at its ends (grips, releases)


def test_the_default_plan_is_unchanged_by_the_fast_profile(plans):
    _, out = plans
    p0, r0, _ = out["default"]
    p1, r1, _ = out["default again"]
    assert not any(k.startswith("blend") or k in ("not blended", "profile") for k in r0.planners)
    assert [ph.name for ph in p0.phases] == [ph.name for ph in p1.phases]
    for a, b in zip(p0.phases, p1.phases, strict=True):
        for arm in a.q:
            np.testing.assert_array_equal(a.q[arm], b.q[arm])
    for ph in p0.phases:  # every segment of the default starts and ends at rest
        for arm in ph.arms if ph.is_motion else ():
            assert not ph.qd[arm][0].any() and not ph.qd[arm][-1].any()


def test_the_fast_cup_plan_executes_in_the_twin(plans):
    _, out = plans
    fast = out["fast"][0]
    rep = replay_plan(fast)
    assert rep.exec_success, rep.note
    assert rep.max_track_err_rad < ExecConfig().track_err_max / 5, rep.max_track_err_rad


def test_a_chain_passes_its_waypoints_at_their_velocities_within_the_limits():
    W = np.array([[0.0, 0.0], [0.6, 0.3], [1.0, 0.3]])
    V = np.array([[0.0, 0.0], [0.4, 0.0], [0.0, 0.0]])
    caps = [np.full(2, 2.0), np.full(2, 1.0)]
    amax, jmax = np.full(2, 5.0), np.full(2, 50.0)
    tr, at = time_chain(W, V, caps, amax, jmax)
    np.testing.assert_allclose(tr.q[at], W, atol=1e-12)
    np.testing.assert_allclose(tr.qd[at], V, atol=1e-12)
    v, a, j = sample_ratios(tr, np.full(2, 2.0), amax, jmax)
    assert v <= 1 + 1e-9 and a <= 1 + 1e-6 and j <= 1 + 1e-6
    # no jump at the inner waypoint: the finite-difference speed there is the set one
    i = at[1]
    np.testing.assert_allclose((tr.q[i + 1] - tr.q[i - 1]) / 0.004, V[1], atol=0.02)
    # faster than stopping there
    stops = time_chain(W, np.zeros_like(V), caps, amax, jmax)[0]
    assert tr.duration < stops.duration


def test_the_twin_tracks_the_fast_profiles_jerk():
    """The twin's servo tracks a fast-profile move (5 rad/s^2) within a few mrad whatever
    the jerk (measured 25 .. 800 rad/s^3: 1.4 mrad at most, mjcf/ur12e/README.md): tracking
    sets no bound on the jerk; the executor's limit is 50 mrad."""
    from planner.motion.timing import time_jerk
    from twin.sim import Twin

    tw = Twin("cup")
    home = tw.get_q("left")
    d = np.r_[1.2, 0.6, -0.8, 0.0, 0.0, 0.0]
    for jerk in (FAST_JERK, 800.0):
        tw.reset()
        tw.set_q("left", home)
        tw.step(20)
        tr = time_jerk(np.array([home, home + d]), UR12E_VMAX * 0.95, np.full(6, FAST_ACCEL),
                       np.full(6, jerk))  # fmt: skip
        err = 0.0
        for q, qd in zip(tr.q, tr.qd, strict=True):
            tw.command("left", q, qd)
            tw.step(1)
            err = max(err, float(np.abs(tw.get_q("left") - q).max()))
        assert err < 0.005, (jerk, err)
