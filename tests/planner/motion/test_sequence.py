"""The full bimanual sequence from a fixed feasible tuple: valid plan, verified at every
2 ms sample, within limits, from home to home; the cup plan executed in twin physics puts
the cup on its target."""

import numpy as np
import pytest

from executor.replay import replay_plan
from planner.motion import KeyPoses, MotionConfig, MotionError, SequencePlanner, build_plan
from planner.motion.verify import verify_plan
from planner.plan import read_plan, write_plan
from tests.planner.motion.tuples import fixed_tuple
from twin.pointcloud import perceive
from twin.scene import build_scene


@pytest.fixture(scope="module", params=["cup", "t_brick", "bridge_brick"])
def planned(request, tmp_path_factory):
    task = request.param
    scene = build_scene(task)
    key = fixed_tuple(task)
    res = SequencePlanner(scene, perceive(scene).P_object).plan(key)
    plan = build_plan(scene, key, res)
    path = write_plan(plan, tmp_path_factory.mktemp(task) / "plan.json")
    return scene, read_plan(path), res


def test_plan_starts_and_ends_at_home(planned):
    scene, plan, _ = planned
    for a in ("left", "right"):
        np.testing.assert_allclose(plan.q_start[a], scene.cell.home(a), atol=1e-9)
        np.testing.assert_allclose(plan.q_end()[a], scene.cell.home(a), atol=1e-9)
    kinds = [ph.kind for ph in plan.phases]
    assert kinds.count("grip") == 2 and kinds.count("release") == 4


def test_plan_is_collision_free_and_within_limits_at_every_sample(planned):
    scene, plan, _ = planned
    v = verify_plan(plan, scene)
    assert v.samples == sum(len(ph.t) for ph in plan.phases if ph.is_motion)
    assert v.collision_free, v.collisions[:3]
    assert not v.limit_violations, v.limit_violations
    # full speed: speed scale 1 of the published limits less the 5 % margin
    assert v.max_v_ratio <= 0.95 + 1e-6
    assert v.max_a_ratio <= 1.10


def test_plan_is_jerk_limited_at_every_sample(planned):
    scene, plan, _ = planned
    jmax = scene.cell.jerk_limits
    for ph in plan.phases:
        if ph.is_motion:
            np.testing.assert_allclose(np.diff(ph.t), 0.002, atol=1e-9)  # whole periods
            for a in ph.arms:
                jerk = np.abs(np.diff(ph.q[a], 3, axis=0)) / 0.002**3
                assert np.all(jerk <= jmax * (1 + 1e-6)), (ph.name, a, (jerk / jmax).max())


def test_metrics_are_reported(planned):
    _, plan, res = planned
    m = plan.metrics
    print(
        f"\n{plan.task}: Traj delta {m['traj_delta_rad']:.2f} rad, Traj len "
        f"{m['traj_len_m']:.2f} m, Dur {m['dur_s']:.2f} s, motion {res.time_s:.2f} s"
    )
    assert 0 < m["traj_delta_rad"] < m["traj_delta_all_rad"] + 1e-9
    assert 0 < m["traj_len_m"] < 10 and 0 < m["dur_s"] < plan.duration


def test_cup_plan_executed_in_physics_reaches_the_target():
    scene = build_scene("cup")
    key = fixed_tuple("cup")
    plan = build_plan(scene, key, SequencePlanner(scene, perceive(scene).P_object).plan(key))
    r = replay_plan(plan)
    assert not r.dropped
    assert r.final_pos_err_m < 0.02 and r.final_angle_err_deg < 15.0 and r.exec_success
    assert r.max_track_err_rad < 0.02  # servo tracked the plan


def test_replay_flags_a_grip_on_nothing():
    scene = build_scene("cup")
    key = fixed_tuple("cup")
    plan = build_plan(scene, key, SequencePlanner(scene, perceive(scene).P_object).plan(key))
    first_grip = next(i for i, ph in enumerate(plan.phases) if ph.kind == "grip")
    plan.phases = [ph for i, ph in enumerate(plan.phases) if i >= first_grip or not ph.is_motion]
    plan.finalize()
    r = replay_plan(plan)  # the left gripper closes at home, far from the cup
    assert r.dropped and not r.exec_success
    assert r.final_pos_err_m > 0.1


def test_unreachable_key_pose_names_it():
    scene = build_scene("cup")
    key = fixed_tuple("cup")
    far = key.pk.copy()
    far[:3, 3] = [-2.5, 0.5, 0.3]
    with pytest.raises(MotionError, match="key pose 'pk'.*out of reach"):
        SequencePlanner(scene, perceive(scene).P_object).plan(KeyPoses(far, key.ho, key.rg, key.pl))


def test_sequential_when_parallel_disabled():
    scene = build_scene("cup")
    res = SequencePlanner(scene, perceive(scene).P_object, MotionConfig(parallel=False)).plan(
        fixed_tuple("cup")
    )
    assert all(len(ph.arms) == 1 for ph in res.phases)
