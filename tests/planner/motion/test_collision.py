"""The cell collision checker classifies contacts as Succ counts them (docs/metrics.md)."""

import numpy as np
import pytest

from planner.motion.collision import CellChecker, Held
from twin.scene import build_scene


@pytest.fixture(scope="module")
def checker():
    return CellChecker(build_scene("t_brick"))


def _home(ch):
    return {a: ch.scene.cell.home(a) for a in ("left", "right")}


def test_home_is_free(checker):
    assert checker.check(_home(checker)) == []


def test_arm_into_table_is_robot_scene(checker):
    q = _home(checker)
    q["left"] = np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0])  # upper arm tilted down into the table
    kinds = {c.kind for c in checker.check(q)}
    assert "robot-scene" in kinds


def test_free_branches_masks_invalid_and_colliding(checker):
    home = _home(checker)
    down = np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0])  # into the table
    q = np.stack([home["left"], down, home["left"]])
    ok = np.array([True, True, False])
    free = checker.free_branches("left", q, ok, {"right": home["right"]})
    assert free.tolist() == [True, False, False]


def test_arms_into_each_other_is_robot_robot(checker):
    q = _home(checker)
    q["left"] = np.array([-1.2, -0.3, 0.0, -1.57, -1.57, 0.0])  # reaching toward +x
    q["right"] = np.array([1.2, -0.3, 0.0, -1.57, -1.57, 0.0])  # reaching toward -x
    kinds = {c.kind for c in checker.check(q)}
    assert "robot-robot" in kinds


def test_held_object_in_shelf_and_gripper_exemption(checker):
    q = _home(checker)
    checker.set_state(q, width={"left": 0.04})
    T_wg = checker.grasp_pose("left")
    # object centred between the pads: the holding gripper touches it, which is allowed
    T_go = np.eye(4)
    T_go[2, 3] = 0.19
    held = Held("left", T_go)
    assert all(c.kind != "robot-object" for c in checker.check(q, held=held))
    # the same object resting (not held) inside the closed gripper counts as robot-object
    checker.set_state(q, width={"left": 0.0}, held=None, T_world_object=T_wg @ T_go)
    assert "robot-object" in {c.kind for c in checker.contacts()}
    # held object pushed into the shelf block: object-scene
    shelf_top = np.eye(4)
    shelf_top[:3, 3] = [0.35, 0.65, 0.1]  # inside the shelf block (top at 0.12)
    checker.set_state(q, held=None, T_world_object=shelf_top)
    assert checker.contacts() == []  # a resting object is not checked against the scene
    checker.held = Held("left", np.linalg.inv(T_wg) @ shelf_top)
    assert "object-scene" in {c.kind for c in checker.contacts()}


@pytest.mark.parametrize("holder", [None, "left", "right"])
def test_fast_arm_check_agrees_with_set_state(holder):
    """arm_free_fn (one arm's joints written per call, the holder's own contacts filtered
    before the narrowphase) gives the verdict and the contacts of a checker without those
    shortcuts, on states drawn around home with the object in the holder's gripper."""
    scene = build_scene("t_brick")
    fast, ref = CellChecker(scene), CellChecker(scene)
    ref.m.geom_contype[:] = scene.model.geom_contype  # the model's own bits, no filtering
    ref.m.geom_conaffinity[:] = scene.model.geom_conaffinity
    ref._obj_bits = None
    home = _home(fast)
    G = np.eye(4)
    G[2, 3] = 0.03  # the object between the pads (touching them), clear of the wrist
    held = None if holder is None else Held(holder, G)
    ctx = dict(width={"left": 0.03, "right": 0.03}, held=held,
               T_world_object=scene.task.T_world_object_init)  # fmt: skip
    rng = np.random.default_rng(0)
    Q = home["left"] + rng.uniform(-1.5, 1.5, (400, 6))
    free = fast.arm_free_fn("left", home, **ctx)
    verdicts = []
    for i, q in enumerate(Q):
        ref.set_state({"left": q, "right": home["right"]}, **ctx)
        expect = not ref.collides()
        assert free(q) == expect
        verdicts.append(expect)
        if i % 10 == 0:  # the checker used in between: the next free() re-applies its context
            fast.set_state({"left": q, "right": home["right"]}, **ctx)
            names = sorted((c.geom1, c.geom2) for c in fast.contacts())
            assert names == sorted((c.geom1, c.geom2) for c in ref.contacts())
            fast.set_state(home)
    assert 0.2 < np.mean(verdicts) < 0.95  # both verdicts occur


def test_a_link_through_the_table_slab_collides(checker):
    """A right-arm configuration a selection once approved (suite_hard_01's regrasp): the
    upper arm runs through the 5 cm table slab, the elbow 40 cm under the table top.
    MuJoCo's capsule/cylinder-box tests report no contact for it (both ends outside the
    slab); the checker's table rule does, and OMPL can never reach it from home."""
    q = _home(checker)
    q["right"] = np.array([-2.234, -4.143, 2.448, -1.25, -4.489, -0.745])
    checker.set_state(q)
    assert checker.collides()
    c = checker.contacts()
    assert c[0].kind == "robot-scene" and c[0].geom1 == "table" and c[0].dist < -0.3
    free = checker.arm_free_fn("right", q)
    assert not free(q["right"]) and free(_home(checker)["right"])
    table, checker._table = checker._table, None  # MuJoCo's verdict alone
    try:
        checker.set_state(q)
        assert not checker.collides()
    finally:
        checker._table = table


def test_unnamed_geoms_are_named_by_their_body_in_contacts(tmp_path):
    """A task file need not name its geoms: a collision reason names the body and the geom's
    index in it, never an empty string."""
    import mujoco

    from planner.motion.collision import geom_label

    p = tmp_path / "tray.xml"
    p.write_text(
        '<mujoco><worldbody><body name="tray" pos="0.1 0.5 0">'
        '<geom type="box" pos="0 0 0.005" size="0.1 0.1 0.005"/>'
        '<geom type="box" pos="0.1 0 0.03" size="0.005 0.1 0.03"/></body>'
        '<body name="object" pos="0.1 0.5 0.05"><freejoint/>'
        '<geom name="can" type="cylinder" size="0.03 0.04"/></body>'
        '<body name="target" mocap="true" pos="-0.2 0.5 0.03" quat="0.7071068 0.7071068 0 0"/>'
        "</worldbody></mujoco>"
    )
    m = build_scene(p).model
    wall = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tray")
    g = int(m.body_geomadr[wall]) + 1
    assert m.geom(g).name == "" and geom_label(m, g) == "tray geom 1"
    assert geom_label(m, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "can")) == "can"
    ch = CellChecker(build_scene(p))
    q = _home(ch)
    ch.set_state(q)
    T = np.eye(4)
    T[:3, 3] = (0.1, 0.5, 0.04)  # the held can pushed into the tray's floor
    found = ch.check(q, held=Held("left", np.linalg.inv(ch.grasp_pose("left")) @ T))
    labels = {c.geom1 for c in found} | {c.geom2 for c in found}
    assert "tray geom 0" in labels and "" not in labels, found
