"""Motion's fallbacks when the chosen key configuration cannot be reached: the next
regrasp branch from home, state restored between tries, the plan verified at 2 ms."""

import json
from pathlib import Path

import numpy as np
import pytest

from planner.handoff import ChosenTuple, held_width, pre_poses
from planner.motion import KeyPoses, MotionConfig, MotionError, SequencePlanner, build_plan
from planner.motion.collision import Held
from planner.motion.verify import verify_plan
from tests.planner.motion.tuples import fixed_tuple
from twin.pointcloud import perceive
from twin.scene import build_scene

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def bridge():
    key = fixed_tuple("bridge_brick")
    scene = build_scene("bridge_brick")
    P = perceive(scene).P_object
    res = SequencePlanner(scene, P).plan(key)
    H, R = res.roles
    # a far RG branch (not the one nearest home) and its pre-regrasp, free at the handover
    sp = SequencePlanner(scene, P)
    sp._reset_state()
    sp.q[H] = res.key_configs["ho"][H]
    G = np.linalg.inv(key.pk) @ scene.task.T_world_object_init
    sp.held, sp.width[H] = Held(H, G), held_width(G, P)
    home = scene.cell.home(R)
    near = sp.key_config(R, key.rg, "rg", q_ref=home)
    far = sp.key_config(R, key.rg, "rg", q_ref=home, exclude=[near])
    far_pre = sp.key_config(R, pre_poses(key, sp.cfg)["prerg"], "pre-regrasp", q_ref=far)
    return scene, P, key, far, far_pre, near


def _unreachable(monkeypatch, goal):
    """OMPL 'finds no path' to the pre-regrasp `goal` (as for a goal in a pocket)."""
    orig = SequencePlanner._to_handover

    def to_handover(self, key, q_ho, q_prerg, pp):
        if np.allclose(q_prerg, goal, atol=1e-6):
            self.failed_segment = f"{self.R} home -> pre-regrasp"
            self.q[self.H] = q_ho  # half-done work the retry must undo
            raise MotionError(f"segment '{self.R} home -> pre-regrasp': OMPL found no path")
        return orig(self, key, q_ho, q_prerg, pp)

    monkeypatch.setattr(SequencePlanner, "_to_handover", to_handover)


def test_the_next_regrasp_branch_is_planned_when_the_chosen_one_is_unreachable(bridge, monkeypatch):
    scene, P, key, far, far_pre, near = bridge
    _unreachable(monkeypatch, far_pre)
    roles = (scene.cell.holding_arm, scene.cell.receiving_arm)
    res = SequencePlanner(scene, P).plan(ChosenTuple(key, roles, {"rg": far, "prerg": far_pre}))
    R = res.roles[1]
    assert res.planners[f"{R} regrasp branch"] == "alternative 1 (from home)"
    # recorded, not silent: the plan lists the fallback and that motion chose RG here
    assert [f["what"] for f in res.fallbacks if f["what"] == "rg"] == ["rg"]
    assert "OMPL found no path" in next(f["reason"] for f in res.fallbacks if f["what"] == "rg")
    assert res.sources["rg"] == res.sources["prerg"] == "motion"
    assert np.abs(res.key_configs["rg"][R] - far).max() > 0.3  # another branch ...
    assert np.abs(res.key_configs["rg"][R] - near).max() < 0.05  # ... the one nearest home
    plan = build_plan(scene, key, res)
    v = verify_plan(plan, scene)
    assert v.ok, v.collisions[:2] or v.limit_violations[:2]
    names = [p.name for p in plan.phases]
    assert names.count(f"{res.roles[0]} grip (pick)") == 1  # nothing from the failed try


def test_without_alternatives_the_failure_names_the_segment(bridge, monkeypatch):
    scene, P, key, far, far_pre, _ = bridge
    _unreachable(monkeypatch, far_pre)
    sp = SequencePlanner(scene, P, MotionConfig(regrasp_alternatives=0))
    with pytest.raises(MotionError, match="home -> pre-regrasp'.*no path"):
        roles = (scene.cell.holding_arm, scene.cell.receiving_arm)
        sp.plan(ChosenTuple(key, roles, {"rg": far, "prerg": far_pre}))


def test_key_configurations_take_the_turn_nearest_the_arm():
    """A pose reached with a wrist one turn away from where the arm is: the same pose one
    turn nearer (within the joint range; the elbow's +-pi range never changes)."""
    from planner.motion.keyconfig import nearest_turn

    here = np.array([0.2, -1.2, 1.6, -4.65, 0.3, 1.7])
    q = np.array([0.2, -1.2, 1.6, 1.25, 0.3, 1.7 + 2 * np.pi - 0.1])
    out = nearest_turn(q, here)
    np.testing.assert_allclose(out, [0.2, -1.2, 1.6, 1.25 - 2 * np.pi, 0.3, 1.6])
    np.testing.assert_allclose(np.cos(out), np.cos(q))
    np.testing.assert_allclose(np.sin(out), np.sin(q))
    # never out of range: 6.0 - 2 pi is in range, 6.0 - 4 pi is not
    edge = nearest_turn(np.array([0, 0, 3.0, 0, 0, 6.0]), np.array([0, 0, -3.0, 0, 0, -7.0]))
    np.testing.assert_allclose(edge, [0, 0, 3.0, 0, 0, 6.0 - 2 * np.pi])
    # a turn 0.2 rad from the range's end is not taken (the approach after a key pose ran
    # into wrist_1's -2 pi limit on suite_medium_04) unless asked for with margin 0
    q, near = np.array([0, 0, 0, 0.2, 0, 0]), np.array([0, 0, 0, -6.0, 0, 0])
    assert nearest_turn(q, near)[3] == pytest.approx(0.2)
    assert nearest_turn(q, near, margin=0.0)[3] == pytest.approx(0.2 - 2 * np.pi)


def test_a_plan_records_the_key_configurations_it_passes(bridge):
    """plan.key_configs are the configurations the arms are in at the grips and the place
    (the bound of Traj delta is computed from them)."""
    scene, P, key, *_ = bridge
    res = SequencePlanner(scene, P).plan(key)
    plan = build_plan(scene, key, res)
    H, R = res.roles
    i_pick, i_rg = plan.phase_index("grip", "pick"), plan.phase_index("grip", "regrasp")
    last = {}
    for ph in plan.phases[: i_rg + 1]:
        for a in ph.arms if ph.is_motion else ():
            last[a] = ph.q[a][-1]
        if ph is plan.phases[i_pick]:
            np.testing.assert_allclose(res.key_configs["pk"][H], last[H])
    np.testing.assert_allclose(res.key_configs["rg"][R], last[R])
    np.testing.assert_allclose(res.key_configs["ho"][H], last[H])


def test_an_approach_through_the_wrist_singularity_stays_near_its_line():
    """suite_medium_05's approved tuple: the regrasp approach line crosses wrist_2 = 0,
    where mink's tracking stalls ('tracking lost'). The approach is then the joint-space
    move within singular_line_tolerance (10 mm) of the line, and the plan verifies at 2 ms;
    with that tolerance at the usual 5 mm the tuple fails as before."""
    d = json.loads((DATA / "suite_medium_05_singular_tuple.json").read_text())
    key = KeyPoses(**{k: np.array(v) for k, v in d["key_poses"].items()})
    q_key = {k: np.array(v) for k, v in d["q_key"].items()}
    scene = build_scene(d["task"])
    P = perceive(scene).P_object
    chosen = ChosenTuple(key, d["roles"], q_key)
    res = SequencePlanner(scene, P).plan(chosen)
    how = res.planners[f"{d['roles'][1]} approach regrasp"]
    assert "off the line" in how
    assert float(how.split("(")[1].split(" mm")[0]) <= 10.0
    v = verify_plan(build_plan(scene, key, res), scene)
    assert v.ok, v.collisions[:2] or v.limit_violations[:2]
    strict = SequencePlanner(scene, P, MotionConfig(singular_line_tolerance=0.005))
    with pytest.raises(MotionError, match="approach regrasp"):
        strict.plan(chosen)


def _medium_17_way_home():
    """suite_medium_17's state after the place: the left arm in a niche beside the right
    arm's base (the plan's state there), a SequencePlanner set to it."""
    d = json.loads((DATA / "medium_17_way_home.json").read_text())
    scene = build_scene(Path(__file__).parents[3] / "mjcf/tasks/suite/suite_medium_17.xml")
    sp = SequencePlanner(scene, perceive(scene).P_object)
    sp.H, sp.R = d["roles"]
    sp._reset_state()
    sp.q = {a: np.array(v) for a, v in d["q"].items()}
    sp.width, sp.T_obj = dict(d["width"]), np.array(d["T_world_object"])
    return scene, sp


def _phases_free(scene, sp, start):
    """Every 2 ms sample of the one-arm phases free, the other arm where it is."""
    from planner.motion.collision import CellChecker

    ck, q = CellChecker(scene), dict(start)
    for ph in sp.phases:
        (arm,) = ph.arms
        for qa in ph.q[arm]:
            ck.set_state({**q, arm: qa}, width=sp.width, T_world_object=sp.T_obj)
            assert not ck.collides(), ph.name
        q[arm] = ph.q[arm][-1]


def test_the_holding_arm_steps_aside_when_the_receiving_arm_has_no_way_home_past_it():
    """suite_medium_17: with the right arm at home its upper arm is in nearly every way back
    of the left arm (OMPL found none). When the plain way home fails (forced here: the own
    RRT-Connect finds one, see below) the right arm turns aside, the left goes home past it,
    the right returns: three free one-arm moves, every 2 ms sample checked with the other arm
    where it is."""
    scene, sp = _medium_17_way_home()
    H, R, start, home = sp.H, sp.R, dict(sp.q), scene.cell.home
    move = sp.move

    def no_way_past_home(arm, q_goal, name):
        if name == "R home" and np.array_equal(sp.q[H], home(H)):
            raise MotionError(f"segment '{name}': found no path (forced)")
        return move(arm, q_goal, name)

    sp.move = no_way_past_home
    sp._way_home(H, R)  # tries the plain way home first: it would be the only phase
    assert [ph.name for ph in sp.phases] == [f"{H} aside", f"{R} -> home", f"{H} -> home"]
    assert f"{H} aside" in sp.planners["R home"]
    assert [f["what"] for f in sp.fallbacks] == [f"{R} -> home"]  # recorded with its reason
    assert f"{H} aside" in sp.fallbacks[0]["reason"]
    assert "found no path (forced)" in sp.fallbacks[0]["reason"]
    for a in (H, R):
        np.testing.assert_allclose(sp.q[a], home(a))
    _phases_free(scene, sp, start)


def test_the_own_planner_finds_the_plain_way_home_on_medium_17():
    """The same state with the own RRT-Connect: the plain way home past the right arm at
    home exists (its first try), so no step aside; every 2 ms sample free."""
    scene, sp = _medium_17_way_home()
    H, R, start, home = sp.H, sp.R, dict(sp.q), scene.cell.home
    sp._way_home(H, R)
    assert [ph.name for ph in sp.phases] == [f"{R} -> home"]
    assert sp.planners["R home"].startswith("rrtconnect") and not sp.fallbacks
    np.testing.assert_allclose(sp.q[R], home(R))
    _phases_free(scene, sp, start)
