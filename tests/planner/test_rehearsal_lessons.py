"""What the planner learns from a failed rehearsal (planner.api.RehearsalLessons): the same
tuple again, or a tuple that carries the object in the grasp it slipped in, is not planned;
a tuple that differs where the failed one slipped is."""

import numpy as np

from planner.api import RehearsalLessons
from planner.handoff import ChosenTuple, same_grasp
from twin.poses import axis_angle_to_mat


def _grasp(x=0.0, y=0.0, z=0.1, turn_deg=0.0):
    G = np.eye(4)
    G[:3, :3] = axis_angle_to_mat((0, 0, 1), np.radians(turn_deg))
    G[:3, 3] = (x, y, z)
    return G


def _tuple(G_pk, G_pl, strategy="handover", ho_x=0.3):
    pose = np.eye(4)
    ho = pose.copy()
    ho[0, 3] = ho_x
    kp = {"pk": pose, "pl": pose} | ({} if strategy == "direct" else {"ho": ho, "rg": ho})
    roles = ("left", "left") if strategy == "direct" else ("left", "right")
    return ChosenTuple(kp, roles, {}, G_pk, G_pl, strategy=strategy)


def test_the_same_grasp_counts_the_grippers_symmetry_and_its_centring():
    G = _grasp()
    assert same_grasp(G, _grasp(turn_deg=180.0))  # the fingers swapped
    assert same_grasp(G, _grasp(x=0.03))  # along the closing axis: the pads centre it
    assert not same_grasp(G, _grasp(y=0.03))
    assert not same_grasp(G, _grasp(turn_deg=40.0))
    assert same_grasp(G, _grasp(y=0.005, turn_deg=10.0))


def test_a_tuple_like_one_that_failed_in_physics_is_not_planned():
    lessons = RehearsalLessons()
    pick, regrasp, other = _grasp(), _grasp(z=-0.1), _grasp(y=0.05)
    failed = _tuple(pick, regrasp)
    assert lessons.why_skip(failed) == ""
    lessons.learn(0, failed, None)
    assert "same tuple as tuple 0" in lessons.why_skip(_tuple(pick, regrasp))
    assert lessons.repeats(_tuple(pick, regrasp))
    # another handover pose with the same grasps: no slip was seen, so it is worth a try
    assert lessons.why_skip(_tuple(pick, regrasp, ho_x=0.4)) == ""
    lessons.learn(
        1,
        _tuple(other, regrasp),
        {"grip": "right grip (regrasp)", "G_object": _grasp(z=-0.1, turn_deg=5.0)},
    )
    why = lessons.why_skip(_tuple(other, regrasp, ho_x=0.5))
    assert "slipped in with tuple 1" in why and "right grip (regrasp)" in why
    assert not lessons.repeats(_tuple(other, regrasp, ho_x=0.5))  # deferred, not dropped
    # a one-arm tuple carries the object in its pick only: the place grasp is the same one
    assert lessons.why_skip(_tuple(pick, pick, strategy="direct")) == ""
    assert lessons.why_skip(_tuple(other, _grasp(y=-0.05))) == ""
