"""Both arms busy at once in the fast profile. Staggered moves (`MotionConfig.stagger`):
two arms' moves that collide when started together and ran one after the other become one
phase in which the second starts part way into the first. On the cup's fixed handover tuple
the receiving arm leaves home while the holding arm is still on its way to the handover: the
plan is shorter, free at every 2 ms sample, within every joint limit, and executes in the
twin. The idle arm aside (`MotionConfig.idle_aside`) in a one-arm plan: the cup's below."""

import numpy as np
import pytest

from executor.replay import replay_plan
from executor.stream import ExecConfig
from planner.motion import MotionConfig, SequencePlanner, build_plan
from planner.motion.segments import delayed
from planner.motion.timing import Trajectory
from planner.motion.verify import verify_plan
from tests.planner.motion.tuples import fixed_tuple
from twin.pointcloud import perceive
from twin.scene import build_scene


def test_delayed_holds_the_start_then_follows_the_trajectory():
    t = np.array([0.0, 0.002, 0.004, 0.005])
    q = np.array([[0.0, 1.0], [0.1, 1.0], [0.2, 1.1], [0.25, 1.2]])
    tr = Trajectory(t, q, np.ones_like(q), 2 * np.ones_like(q))
    d = delayed(tr, 3)
    np.testing.assert_allclose(d.t, [0, 0.002, 0.004, 0.006, 0.008, 0.010, 0.011])
    np.testing.assert_array_equal(d.q[:3], np.repeat(q[:1], 3, 0))
    np.testing.assert_array_equal(d.q[3:], q)
    assert not d.qd[:3].any() and not d.qdd[:3].any()
    np.testing.assert_array_equal(d.qd[3:], tr.qd)
    assert delayed(tr, 0) is tr


@pytest.fixture(scope="module")
def plans():
    key = fixed_tuple("cup")
    scene = build_scene("cup")
    P = perceive(scene).P_object
    out = {}
    for st in (False, True):
        sp = SequencePlanner(scene, P, MotionConfig.fast(stagger=st))
        res = sp.plan(key)
        out[st] = (build_plan(scene, key, res), res, sp)
    return scene, out


def test_stagger_is_off_by_default_and_on_in_the_fast_profile():
    assert not MotionConfig().stagger and MotionConfig.fast().stagger


def test_the_staggered_plan_is_shorter_free_and_within_limits(plans):
    scene, out = plans
    (p0, r0, _), (p1, r1, sp) = out[False], out[True]
    assert not any(k.startswith("stagger") for k in r0.planners)
    notes = {k: v for k, v in r1.planners.items() if k.startswith("stagger")}
    assert notes, r1.planners
    assert p1.duration < p0.duration - 0.5, (p1.duration, p0.duration)
    ver = verify_plan(p1, scene, accel_limits=sp.amax)
    assert ver.collision_free, ver.collisions[:3]
    assert ver.ok, ver.limit_violations[:3]
    # the phase named in the note (or the blend it became part of): one arm at rest at its
    # start for a while, then moving while the other arm is still moving
    name = next(iter(notes)).removeprefix("stagger: ")
    ph = next(p for p in p1.phases if name in p.name)
    assert len(ph.arms) == 2
    moving = {a: np.flatnonzero(np.abs(np.diff(ph.q[a], axis=0)).max(1) > 1e-9) for a in ph.arms}
    late = max(ph.arms, key=lambda a: moving[a][0])
    early = min(ph.arms, key=lambda a: moving[a][0])
    assert moving[late][0] > moving[early][0]  # it waits (the blend may shorten the wait) ...
    assert moving[late][0] < moving[early][-1]  # ... and starts before the other one stops


def test_the_staggered_plan_executes_in_the_twin(plans):
    p1 = plans[1][True][0]
    rep = replay_plan(p1)
    assert rep.exec_success, rep.note
    assert rep.max_track_err_rad < ExecConfig().track_err_max / 5, rep.max_track_err_rad


def test_the_idle_arm_turns_aside_for_the_one_arm_cup_plan():
    """The cup's one-arm plan (fast profile): the working arm's transfer and way home pass
    the idle arm's gripper at home (planned around it); with the idle arm turned aside while
    the working arm goes to the pick, and back while it returns, both are straight, and the
    plan is shorter, free, within limits and executes."""
    from planner.api import PlanConfig, plan

    assert not MotionConfig().idle_aside and MotionConfig.fast().idle_aside
    res = plan("cup", PlanConfig(motion=MotionConfig.fast()))
    p = res.plan
    note = p.scores["segments"]["idle aside"]
    assert note.startswith("kept: right aside tried"), note
    at_home = float(note.rsplit("with it at home ", 1)[1].removesuffix(" s"))
    assert p.duration < at_home - 0.2, (p.duration, at_home)
    assert p.settings["strategy"] == "direct"
    moving = [ph for ph in p.phases if ph.is_motion and "right" in ph.arms]
    assert len(moving) == 2  # aside with the way to the pick, back with the way home
    assert np.allclose(moving[-1].q["right"][-1], moving[0].q["right"][0])  # home again
    scene = build_scene("cup")
    ver = verify_plan(p, scene, accel_limits=MotionConfig.fast().accel_limits)
    assert ver.collision_free and ver.ok, (ver.collisions[:3], ver.limit_violations[:3])
    rep = replay_plan(p)
    assert rep.exec_success, rep.note
