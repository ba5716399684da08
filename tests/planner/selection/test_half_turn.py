"""The gripper's half turn (planner.selection.half_turn): q6 + pi is the grasp turned by pi
about its approach axis, the gripper's collision geometry maps onto itself under it, and the
selection hands motion the turn of each grasp with the shorter estimated cycle."""

from dataclasses import replace

import numpy as np
import pytest

from planner.api import PlanConfig, Planner
from planner.kinematics.fk import fk_np
from planner.selection.cycle import cycle_estimate
from planner.selection.half_turn import (
    HALF_TURN,
    fastest_turns,
    gripper_half_turn_symmetric,
    half_turned,
    mount_commutes,
)
from twin.gripper import gripper_geometry


def test_the_gripper_is_symmetric_under_a_half_turn_and_a_lopsided_one_is_not():
    g = gripper_geometry()
    assert gripper_half_turn_symmetric(g)
    name, c, h, side = next(b for b in g.boxes if b[3] == 1)  # a finger's box
    moved = tuple((n, (c[0], c[1] + 0.01, c[2]), h, s) if n == name else (n, c, h, s)
                  for n, c, h, s in g.boxes)  # fmt: skip
    assert not gripper_half_turn_symmetric(replace(g, boxes=moved))


def test_a_mount_commutes_with_the_half_turn_only_about_the_approach_axis():
    T = np.eye(4)
    assert mount_commutes(T)
    T[:3, 3] = [0.0, 0.0, 0.03]  # an offset along the axis, a turn about it
    c, s = np.cos(0.7), np.sin(0.7)
    T[:2, :2] = [[c, -s], [s, c]]
    assert mount_commutes(T)
    T[0, 3] = 0.01  # off the axis
    assert not mount_commutes(T)
    tilt = np.eye(4)
    tilt[1:3, 1:3] = [[np.cos(0.2), -np.sin(0.2)], [np.sin(0.2), np.cos(0.2)]]
    assert not mount_commutes(tilt)


@pytest.fixture(scope="module")
def cup():
    return Planner("cup")


@pytest.fixture(scope="module")
def direct(cup):
    sel, _ = cup.select(PlanConfig(seed=0, strategy="direct"), 0)
    assert sel.feasible, sel.reason
    return sel


def test_the_cup_one_armed_is_handed_to_motion_turned_and_its_cycle_is_shorter(cup, direct):
    cell = cup.scene.cell
    rec = direct.extra["half_turn"]
    # the cup's seed-0 pick has q6 near 3 rad from home's 0 as the IK gives it
    assert rec["turned"] == ["one arm"] and rec["after_s"] < rec["before_s"] - 0.2
    t = direct.tuples[0]
    assert cycle_estimate(cell, t) == pytest.approx(rec["after_s"])
    assert abs(t.q["pk"][5]) < 1.0
    # turned back, it is the IK's own tuple: q6 differs by pi (mod 2 pi), joints 1-5 agree
    back = half_turned(t, cell, True, True)
    for p, q in t.q.items():
        d = np.remainder(back.q[p] - q + np.pi, 2 * np.pi) - np.pi
        assert np.allclose(d[:5], 0.0, atol=1e-12) and abs(abs(d[5]) - np.pi) < 1e-12, p
    assert np.allclose(back.key_poses.pk, t.key_poses.pk @ HALF_TURN)
    assert np.allclose(back.G_pk, t.G_pk @ HALF_TURN) and np.allclose(back.G_pl, t.G_pl @ HALF_TURN)
    # and each configuration reaches its key pose, turned or not (the same grip)
    arm = t.roles.holding
    for tt in (t, back):
        for p in ("pk", "pl"):
            T = fk_np(tt.q[p], cell.T_world_base(arm), cell.T_flange_grasp)
            assert np.allclose(T, getattr(tt.key_poses, p), atol=1e-6), p
    # the object in the hand is the same: the object-frame grasp composes to the same pose
    assert np.allclose(t.key_poses.pk @ np.linalg.inv(t.G_pk),
                       back.key_poses.pk @ np.linalg.inv(back.G_pk), atol=1e-9)  # fmt: skip


def test_the_fastest_turns_of_a_turned_tuple_turn_it_back_no_further(cup, direct):
    cell = cup.scene.cell
    t = direct.tuples[0]
    again, rec = fastest_turns(cell, t)
    assert rec["turned"] == [] and again is t
    # from the IK's tuple the search finds the same turn
    back = half_turned(t, cell, True, True)
    best, rec2 = fastest_turns(cell, back)
    assert rec2["turned"] == ["one arm"]
    for p in t.q:
        assert np.allclose(best.q[p], t.q[p], atol=1e-9), p


def test_a_one_arm_tuple_cannot_turn_one_end(cup, direct):
    with pytest.raises(ValueError, match="one grasp"):
        half_turned(direct.tuples[0], cup.scene.cell, True, False)
