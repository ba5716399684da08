"""The scene-aware selection (mode `scene`): screening, resampling, arm roles, pre-poses in
the filter, and the failure reason of an unreachable task."""

from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from planner.handoff import ChosenTuple, KeyPoses, MotionConfig, Roles, held_width
from planner.selection import SCENE, SamplerConfig, SceneConfig, Selector
from planner.selection.filter import TupleFilter
from planner.selection.resample import (
    Particles,
    ResampleConfig,
    ess,
    normalized_weights,
    systematic,
)
from planner.selection.scene import SceneSelection

#: a small scene selection: few proposals, one batch
SUITE = Path(__file__).resolve().parents[3] / "mjcf" / "tasks" / "suite"
SMALL = SceneConfig(proposals=96, keep=12, handovers=4, max_batches=1)


@pytest.fixture(scope="module")
def cup():
    return Selector("cup")


def _down(p) -> np.ndarray:
    """A grasp pose approaching straight down (grasp z = -world z) at position p."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = p
    return T


# --- screening ----------------------------------------------------------------------------
def test_a_grasp_through_the_table_is_screened_out_a_free_one_kept(cup):
    ss = SceneSelection(cup)
    p = cup.ctx.scene.task.T_world_object_init[:3, 3]
    free = _down([p[0], p[1], 0.30])  # high above the cup, reachable by the left arm
    through = _down([p[0] + 0.12, p[1], -0.01])  # gripper origin below the table top
    counts = Counter()
    out = ss.screen("pick", np.stack([free, through]), ["left"], SceneConfig(), counts)
    assert out["left"].tolist() == [0]  # only the free one goes on to pairing
    assert counts["pick_sdf"] == 1 and counts["pick_left_ik"] == 0
    # the screen's clearance agrees with the exact checker on the rejected one
    f = cup.filter
    sol = f._ik("left", through[None])
    assert not f.checker.free_branches(
        "left", sol.q[0], sol.ok[0], {"right": f.home["right"]}, width={"left": 0.05}
    ).any()


def test_the_screen_sdf_sees_the_clearance_above_a_thin_bin_wall():
    import mujoco

    sel = Selector("bridge_brick")
    ss = SceneSelection(sel)
    m = sel.ctx.scene.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    g = m.geom("bin_wall_right")  # 1 cm thick, thinner than the 2 cm voxels
    p = d.geom_xpos[g.id]
    probe = torch.tensor([[p[0], p[1], p[2] + g.size[2] + 0.08]], dtype=torch.float32)
    assert float(ss.sdf(probe)[0]) > 0.06  # 8 cm above the wall's top
    # the context's SDF (the method's energies, unchanged) reads ~0 there: the sign of the
    # wall's mixed normals
    assert float(sel.ctx.sdf(probe)[0]) < 0.01


# --- resampling ---------------------------------------------------------------------------
def test_weights_ess_and_systematic_resampling():
    w = normalized_weights(torch.tensor([0.0, np.log(3.0), -np.inf, float("nan")]))
    np.testing.assert_allclose(w.numpy(), [0.25, 0.75, 0.0, 0.0], atol=1e-12)
    assert ess(torch.full((8,), 1 / 8)) == pytest.approx(8.0)
    assert ess(w) == pytest.approx(1 / (0.25**2 + 0.75**2))
    g = torch.Generator().manual_seed(0)
    assert systematic(torch.tensor([0.0, 0.0, 1.0, 0.0]), g).tolist() == [2, 2, 2, 2]
    idx = systematic(torch.tensor([0.5, 0.5]), g)
    assert sorted(idx.tolist()) == [0, 1]  # systematic: exact counts for exact weights


def test_feynman_kac_weights_telescope_and_degeneracy_keeps_the_population():
    cfg = ResampleConfig(tau=2.0, ess_frac=1e-9, start=3)  # never resample
    pop = Particles(3, cfg, torch.Generator().manual_seed(0))
    assert pop.step(torch.tensor([1.0, 2.0, 3.0])) is None
    assert pop.step(torch.tensor([0.0, 4.0, 1.0])) is None
    # after two steps the weights are exp(-E_last / tau): the potentials telescope
    np.testing.assert_allclose(pop.logw.numpy(), -np.array([0.0, 4.0, 1.0]) / 2.0)
    # no finite energy at all: nothing is resampled, the weights restart
    pop2 = Particles(4, ResampleConfig(), torch.Generator().manual_seed(0))
    assert pop2.step(torch.full((4,), float("inf"))) is None
    assert pop2.degenerate == 1 and torch.all(pop2.logw == 0)
    # one good particle among hopeless ones: the population collapses onto it
    pop3 = Particles(4, ResampleConfig(tau=0.1), torch.Generator().manual_seed(0))
    idx = pop3.step(torch.tensor([50.0, 0.0, 50.0, 50.0]))
    assert idx.tolist() == [1, 1, 1, 1] and pop3.resampled == 1


def test_resampled_proposals_same_seed_same_result_and_fewer_collisions(cup):
    ss = SceneSelection(cup)
    sc = SceneConfig(proposals=64)
    a, sa = ss.propose(sc, 5)
    b, _ = ss.propose(sc, 5)
    c, _ = ss.propose(sc, 6)
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert sa["resampled"] > 0
    plain, _ = ss.propose(SceneConfig(proposals=64, resample=None), 5)
    feats = cup.sampler.feats

    def energy(x):
        return ss.screen_energy(cup.prior.to_pose(x[:64], feats), "pick").mean()

    assert energy(a) < energy(plain)  # the picks are steered out of the table


def test_algorithm_1_with_resampling_is_seeded_and_off_by_default(cup):
    small = dict(pairs=32, k=2, mcmc=2)
    a = cup.sampler.run(SamplerConfig(seed=2, resample=ResampleConfig(tau=0.5), **small))
    pa = cup.sampler.particles
    b = cup.sampler.run(SamplerConfig(seed=2, resample=ResampleConfig(tau=0.5), **small))
    assert torch.equal(a.batch.pk, b.batch.pk) and torch.equal(a.ho, b.ho)
    assert pa is not None and pa.resampled + pa.degenerate >= 0
    cup.sampler.run(SamplerConfig(seed=2, **small))
    assert cup.sampler.particles is None  # the method's modes: no resampling


# --- roles --------------------------------------------------------------------------------
RIGHT_SIDE = """<mujoco><worldbody>
<body name="object" pos="0.85 0.45 0.08"><freejoint/>
<geom type="box" size="0.025 0.025 0.08" mass="0.3"/></body>
<body name="target" mocap="true" pos="-0.85 0.45 0.08"/>
</worldbody></mujoco>"""


def test_an_object_in_front_of_the_right_arm_is_picked_by_the_right_arm(tmp_path):
    path = tmp_path / "right_side.xml"
    path.write_text(RIGHT_SIDE)
    sel = Selector(str(path))
    s = sel.select(SamplerConfig(mode=SCENE, seed=0, pairs=48, scene=SMALL))
    assert s.feasible, s.reason
    # the cell config's roles are left picks, right places
    assert s.best.roles == Roles("right", "left")
    assert s.best.config("pk")[0] == "right" and s.best.config("pl")[0] == "left"
    assert all(t.roles == Roles("right", "left") for t in s.tuples)
    # with the cell's roles as a constraint there is nothing to find
    c = sel.select(SamplerConfig(mode=SCENE, seed=0, pairs=48, scene=SceneConfig(
        proposals=96, keep=12, handovers=4, max_batches=1, roles="cell")))  # fmt: skip
    assert not c.feasible and "out of reach" in c.reason


def test_the_api_passes_each_tuples_roles_and_configurations_to_motion():
    """A ChosenTuple carries its roles and the configurations of every pose it checked;
    motion takes both from it (no dict-shaped tuples, no roles looked up by rank)."""
    kp = KeyPoses(*(np.eye(4) for _ in range(4)))
    t = ChosenTuple(kp, ("right", "left"), {"pk": np.zeros(6), "place": np.ones(6)})
    assert t.roles == Roles("right", "left") and t.config("pk")[0] == "right"
    assert t.config("place")[0] == "left" and t.config("prerg") == ("left", None)
    back = ChosenTuple.from_dict(t.to_dict())
    assert back.roles == t.roles and np.array_equal(back.q["place"], np.ones(6))
    with pytest.raises(ValueError, match="unknown key configuration"):
        ChosenTuple(kp, ("left", "right"), {"lift": np.zeros(6)})


# --- the filter checks the motion's pre-poses ---------------------------------------------
def test_a_blocked_place_pose_or_pre_place_is_rejected_by_the_filter(cup):
    s = cup.select(SamplerConfig(mode=SCENE, seed=0, pairs=48, scene=SMALL))
    assert s.feasible, s.reason
    kp, (H, R) = s.best.key_poses, s.best.roles
    P = cup.ctx.perception.P_object

    def place(motion):
        f = TupleFilter(cup.ctx.scene, P, motion)
        return f.place_check(R, H, 0, f.place_ik(R, kp.pl[None]), kp.pl)

    assert place(MotionConfig()).ok  # what the filter approved with the motion's config
    # the motion's place pose 3 cm into the table (place_clearance): the held object hits it
    assert place(MotionConfig(place_clearance=-0.03)).lost == "pl_pre"
    # a pre-place 1.5 m back along the approach: out of reach
    assert place(MotionConfig(pregrasp_offset=1.5)).lost == "pl_pre"
    # the same tuple through the whole filter: rejected there, not left to the motion
    f = TupleFilter(cup.ctx.scene, P, MotionConfig(place_clearance=-0.03))
    r = f.run(kp.pk[None], kp.ho[None], kp.rg[None], kp.pl[None], roles=tuple(s.best.roles))
    assert r.cf == 0 and r.lost["pl_pre"] == 1


def test_the_handover_is_checked_with_both_grippers_closed_and_the_release_opening(cup):
    """The filter's handover state: both grippers on the object, then the holding one at
    the first free opening of the motion's release widths; grippers that touch there are
    rejected by the filter (rg_collision), not left to the motion."""
    from planner.handoff import release_widths

    s = cup.select(SamplerConfig(mode=SCENE, seed=0, pairs=48, scene=SMALL))
    assert s.feasible, s.reason
    H, R = s.best.roles
    q = s.best.q
    kp = s.best.key_poses
    f = cup.filter
    G_pk = np.linalg.inv(kp.pk) @ f.T0
    G_pl = np.linalg.inv(kp.pl) @ f.T1
    w_pk, w_pl = held_width(G_pk, f.P), held_width(G_pl, f.P)
    w = f._handover_release(H, R, q["ho"], q["rg"], w_pk, w_pl, G_pk, G_pl)
    assert w in release_widths(w_pk, f.motion, f.stroke)
    # the receiving gripper where the holding one is: the grippers overlap, no tuple
    sol = f._ik(R, kp.ho[None])
    q_same = sol.q[0, np.flatnonzero(sol.ok[0])[0]]
    assert f._handover_release(H, R, q["ho"], q_same, w_pk, w_pl, G_pk, G_pl) is None


# --- the adaptive budget ------------------------------------------------------------------
class StepClock:
    """A clock that advances `step` seconds per reading."""

    def __init__(self, step: float):
        self.t, self.step = 0.0, step

    def __call__(self) -> float:
        self.t += self.step
        return self.t


def test_further_batches_until_the_cf_target_or_the_time_budget(cup):
    def run(clock, **kw):
        sc = SceneConfig(proposals=128, keep=12, handovers=2, max_batches=3, **kw)
        return SceneSelection(cup, clock=clock).run(
            SamplerConfig(mode=SCENE, seed=0, pairs=64, scene=sc)
        )

    never = dict(cf_target=10**6, feasible_batches=3)
    frozen = run(StepClock(0.0), **never)
    assert frozen.cf >= 1 and frozen.screen["batches"] == 3  # target never reached: all
    assert frozen.screen["pick_proposed"] == 3 * 128
    # by default, once a tuple is feasible, two batches at most: a count, not a clock
    two = run(StepClock(0.0), cf_target=10**6)
    assert two.cf >= 1 and two.screen["batches"] == 2
    reached = run(StepClock(0.0), cf_target=1)
    assert reached.cf >= 1 and reached.screen["batches"] == 1
    # 10 s per clock reading: the budget is spent by the first batch, which found a tuple
    late = run(StepClock(10.0), time_budget_s=5.0, max_time_s=1e9, **never)
    assert late.cf >= 1 and late.screen["batches"] == 1
    # a busy machine: wall time runs (10 s per reading), this process's CPU time does not;
    # a CPU budget (time_budget_s) is counted in CPU time, so all batches run, as when idle
    sc = SceneConfig(proposals=128, keep=12, handovers=2, max_batches=3, time_budget_s=5.0,
                     max_time_s=1e9, **never)  # fmt: skip
    busy = SceneSelection(cup, clock=StepClock(10.0), budget_clock=StepClock(0.0)).run(
        SamplerConfig(mode=SCENE, seed=0, pairs=64, scene=sc)
    )
    assert busy.screen["batches"] == 3 and busy.cf == frozen.cf

    # with nothing feasible (no grasp reaches a confidence floor above 1, and no geometric
    # candidates, which the labels gate instead) the budget does not stop the search,
    # max_time_s does
    def none(clock, **kw):
        sc = SceneConfig(proposals=32, keep=2, max_batches=3, time_budget_s=5.0, geometric=0,
                         **kw)  # fmt: skip
        return SceneSelection(cup, clock=clock).run(
            SamplerConfig(mode=SCENE, seed=0, pairs=4, min_confidence=1.01, scene=sc)
        )

    s_all, s_cut = none(StepClock(10.0), max_time_s=1e9), none(StepClock(10.0), max_time_s=5.0)
    assert s_all.cf == s_cut.cf == 0
    assert s_all.screen["batches"] == 3 and s_cut.screen["batches"] == 1
    # the counts per filter are reported either way
    for s in (frozen, reached, late, s_all, s_cut):
        assert s.n == s.cf + sum(s.lost.values())


# --- an unreachable task ------------------------------------------------------------------
UNREACHABLE = """<mujoco><worldbody>
<body name="object" pos="-0.3 0.6 0.03"><freejoint/><geom type="box" size="0.03 0.03 0.03"/></body>
<body name="target" mocap="true" pos="0 0.95 1.45"/>
</worldbody></mujoco>"""


def test_an_unreachable_target_ends_in_time_and_says_what_to_change(tmp_path):
    path = tmp_path / "far_target.xml"
    path.write_text(UNREACHABLE)
    sel = Selector(str(path))
    s = sel.select(SamplerConfig(mode=SCENE, seed=0, scene=SceneConfig(proposals=96, keep=12)))
    assert not s.feasible and s.cf == 0
    assert s.screen["batches"] == 1  # nothing reachable: no further batch is drawn
    assert s.reason.startswith("no feasible tuple: the target at (0.00, 0.95, 1.45) m is out of")
    assert "move it closer to an arm" in s.reason and "\n" not in s.reason
    # through the planning API (what `python -m planner` and `make sim` use): exit code 4
    from planner.api import EXIT_INFEASIBLE, PlanConfig, Planner

    res = Planner(str(path), selector=sel).run(PlanConfig(attempts=1))
    assert not res.ok and res.exit_code == EXIT_INFEASIBLE == 4
    assert "out of reach" in res.reason and res.selection.mode == SCENE
    # auto: the dense check of the ends comes before a placement is searched, and no arm
    # has a free grasp at this target, so none is (every strategy must place there)
    assert (
        "placement: not searched: a dense check of 3000 candidate grasps finds none free "
        "for either arm at the place"
    ) in res.reason
    assert "end_check_s" in res.selection.timings
    assert "placement_s" not in res.selection.timings


# --- closed fingers against the fixtures ---------------------------------------------------
def test_primitive_sdf_is_exact_for_boxes_and_cylinders():
    import mujoco

    from planner.selection.geomsdf import PrimitiveSDF

    sel = Selector("bridge_brick")
    m = sel.ctx.scene.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    prim = PrimitiveSDF(sel.ctx.scene)
    assert prim.covered and "table" in prim.names
    g = m.geom("bin_wall_right")  # a 1 cm wall: what the 2 cm voxel grid cannot resolve
    R, p, h = d.geom_xmat[g.id].reshape(3, 3), d.geom_xpos[g.id], m.geom_size[g.id]
    local = np.array([[0, 0, 0], [h[0] + 0.004, 0, 0], [0, 0, h[2] + 0.03], [h[0] - 0.002, 0, 0]])
    world = torch.as_tensor(local @ R.T + p, dtype=torch.float32)
    got = prim(world).numpy()
    # inside: minus the distance to the nearest face; outside: the distance to the box
    np.testing.assert_allclose(got, [-min(h), 0.004, 0.03, -0.002], atol=2e-4)
    assert float(prim(torch.tensor([[0.0, 0.3, -0.004]]))[0]) == pytest.approx(-0.004, abs=1e-4)


def test_primitive_sdf_matches_mujoco_distances_for_every_primitive_type():
    """Every primitive type the screen covers (a turned box, cylinder and capsule, a sphere,
    a tilted plane), 120 points around each, inside and outside: the batched signed distance
    equals MuJoCo's own mj_geomDistance to a 1 mm probe sphere (plus its radius)."""
    from types import SimpleNamespace

    import mujoco

    from planner.selection.geomsdf import PrimitiveSDF

    xml = """<mujoco><worldbody>
    <geom name="b" type="box" size="0.05 0.02 0.03" pos="0.3 0 0.1" euler="10 20 30"/>
    <geom name="c" type="cylinder" size="0.04 0.06" pos="-0.3 0.1 0.2" euler="40 0 15"/>
    <geom name="s" type="sphere" size="0.05" pos="0 0.4 0.1"/>
    <geom name="k" type="capsule" size="0.02 0.08" pos="0 -0.4 0.3" euler="0 70 10"/>
    <geom name="f" type="plane" size="1 1 0.1" pos="0 0 -0.2" euler="5 -8 0"/>
    <body name="probe" mocap="true" pos="0 0 2">
      <geom name="p" type="sphere" size="0.001" contype="0" conaffinity="0"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    rng = np.random.default_rng(0)
    probe = m.geom("p").id
    for name in "bcskf":
        g = m.geom(name).id
        prim = PrimitiveSDF(SimpleNamespace(model=m, scene_geoms=[g]))
        assert prim.covered and prim.names == [name]
        spread = np.repeat([[0.15], [0.04]], 60, 0)  # half of them close in
        P = d.geom_xpos[g] + rng.uniform(-1.0, 1.0, (120, 3)) * spread
        got = prim(torch.as_tensor(P, dtype=torch.float32)).numpy()
        ref = []
        for p in P:
            d.mocap_pos[0] = p
            mujoco.mj_forward(m, d)
            ref.append(mujoco.mj_geomDistance(m, d, g, probe, 1.0, None) + 0.001)
        assert (got < 0).any() and (got > 0).any(), name  # both sides were probed
        np.testing.assert_allclose(got, ref, atol=1e-6, err_msg=name)


def test_closed_fingers_under_the_support_are_screened_out_and_the_exact_check_agrees(cup):
    """A top-down pick whose closed fingertips end 4 mm inside the table is rejected before
    pairing (`pick_fingers`); 4 mm above the table it is not; the exact checker, fingers
    closed at the same width, agrees on both."""
    from planner.handoff import held_width
    from planner.motion.collision import Held
    from twin.gripper import gripper_geometry

    ss = SceneSelection(cup)
    g = gripper_geometry()
    tip = max(c[2] + h[2] for _n, c, h, side in g.boxes if side)  # fingertip along z
    T0 = cup.ctx.scene.task.T_world_object_init
    p = T0[:3, 3]
    poses = [_down([p[0], p[1], tip + dz]) for dz in (-0.004, 0.004)]
    counts = Counter()
    ss.screen("pick", np.stack(poses), ["left"], SceneConfig(), counts)
    assert counts["pick_fingers"] == 1
    G = np.linalg.inv(T0) @ np.stack(poses)
    clr = ss.finger_clearance(torch.as_tensor(G, dtype=torch.float32), "pick").numpy()
    assert clr[0] == pytest.approx(-0.004, abs=1.5e-3) and clr[1] > 0.002
    f = cup.filter
    for T, deep in zip(poses, (True, False), strict=True):
        Gi = np.linalg.inv(T) @ T0
        w = held_width(Gi, f.P)
        sol = f._ik("left", T[None])
        free = f.checker.free_branches(
            "left", sol.q[0], sol.ok[0], {"right": f.home["right"]},
            width={"left": w, "right": f.stroke}, held=Held("left", Gi),
        )  # fmt: skip
        assert free.any() != deep


def test_a_grasp_with_its_fingertips_in_the_support_is_raised_until_they_clear_it(cup):
    """Pads taller than the object is high above its support: the proposal is moved up (in
    the world) until the closed fingers clear it, if the pads still close on the object."""
    from planner.selection.scene import FINGER_MARGIN
    from twin.gripper import gripper_geometry

    ss = SceneSelection(cup)
    g = gripper_geometry()
    tip = max(c[2] + h[2] for _n, c, h, side in g.boxes if side)
    T0 = cup.ctx.scene.task.T_world_object_init
    p = T0[:3, 3]
    deep = _down([p[0], p[1], tip - 0.004])  # fingertips 4 mm inside the table
    lost = _down([p[0], p[1], tip - 0.2])  # 20 cm deep: not a repair, left for the screen
    G = np.linalg.inv(T0) @ np.stack([deep, lost])
    G2, n = ss.raise_fingers(G, "pick")
    assert n == 1
    clr = ss.finger_clearance(torch.as_tensor(G2, dtype=torch.float32), "pick").numpy()
    assert clr[0] >= FINGER_MARGIN - 1e-4 and clr[0] < FINGER_MARGIN + 0.003
    np.testing.assert_allclose(G2[1], G[1])
    up = (T0 @ G2[0])[:3, 3] - deep[:3, 3]
    np.testing.assert_allclose(up[:2], 0, atol=1e-9)
    assert 0.004 < up[2] < 0.009


def test_grippers_closed_on_the_object_overlap_by_their_boxes_not_their_arms():
    """The pair test: two grippers facing each other overlap while their fingertips reach
    past each other's, and not when one is turned 90 deg about the approach (the fingers
    interleave) or a few cm apart; the 3 mm gap counts."""
    from planner.selection.geomsdf import grippers_overlap
    from twin.gripper import gripper_geometry

    tip = max(c[2] + h[2] for _n, c, h, side in gripper_geometry().boxes if side)

    def T(z, turn=False):
        M = np.eye(4)
        M[:3, :3] = np.diag([1.0, -1.0, -1.0])  # facing back along -z
        if turn:
            M[:3, :3] = M[:3, :3] @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
        M[2, 3] = z
        return M

    I, w = np.eye(4)[None], np.array([0.04])
    hit = [grippers_overlap(I, w, T(z)[None], w)[0] for z in (2 * tip - 0.01, 2 * tip + 0.01)]
    assert hit == [True, False]
    assert not grippers_overlap(I, w, T(2 * tip - 0.01, turn=True)[None], w)[0]
    assert grippers_overlap(I, w, T(2 * tip + 0.002)[None], w, margin=0.003)[0]


def test_an_off_centre_grasp_is_moved_along_its_closing_axis_onto_the_object(cup):
    """Closing off centre pushes the object by the offset; the proposal is centred first."""
    ss = SceneSelection(cup)
    T0 = cup.ctx.scene.task.T_world_object_init
    p = T0[:3, 3]
    from twin.gripper import gripper_geometry

    g = _down([p[0], p[1], p[2] + gripper_geometry().pad_center_z])  # pads at the middle
    G = np.linalg.inv(T0) @ np.stack([g, g])
    G[1, :3, 3] += 0.015 * G[1, :3, 0]  # 15 mm off along the closing axis
    lab = cup.labeler._lines(G)
    off0 = lab["centre_offset"]
    assert abs(off0[1] - off0[0]) == pytest.approx(0.015, abs=0.002)
    Gc, n = ss.centre(G)
    assert n >= 1
    off = cup.labeler._lines(Gc)["centre_offset"]
    assert np.abs(off).max() < 0.002
    np.testing.assert_allclose(Gc[:, :3, :3], G[:, :3, :3])  # moved, not turned


# --- the open gripper against thin fixtures, turned grasps, crowded pairs -------------------
BAR = """<mujoco><worldbody>
<geom name="bar" type="box" pos="-0.3 {y} {z}" size="0.15 0.005 0.005"/>
<body name="object" pos="-0.3 0.45 0.04"><freejoint/>
<geom type="box" size="0.025 0.025 0.04" mass="0.2"/></body>
<body name="target" mocap="true" pos="0.3 0.45 0.04"/>
</worldbody></mujoco>"""


def test_a_palm_through_a_thin_bar_is_screened_out_and_the_exact_check_agrees(tmp_path):
    """A 1 cm bar through the open gripper's palm (outside its fingers) is a blur in the
    2 cm voxel grid; the exact open-gripper screen rejects that pick before its quality
    and exact checks (`pick_gripper`) and keeps the same grasp 12 cm higher (palm above the
    bar), and the exact checker agrees on both."""
    from twin.gripper import gripper_geometry

    palm = next((c, h) for n, c, h, _s in gripper_geometry().boxes if n == "palm_col")
    z0 = 0.05 + gripper_geometry().pad_center_z  # a top-down pick: pads 1 cm above the middle
    bar_z = z0 - palm[0][2]  # the palm's centre height for that pick
    path = tmp_path / "bar.xml"
    path.write_text(BAR.format(y=0.45 + 0.025, z=bar_z))
    sel = Selector(str(path))
    ss = SceneSelection(sel)
    poses = [_down([-0.3, 0.45, z0 + dz]) for dz in (0.0, 0.12)]
    counts = Counter()
    ss.screen("pick", np.stack(poses), ["left"], SceneConfig(), counts)
    assert counts["pick_fingers"] == 0
    T0 = sel.ctx.scene.task.T_world_object_init
    G = np.linalg.inv(T0) @ np.stack(poses)
    assert ss.unblocked("pick", G, np.array([0, 1]), 2, counts).tolist() == [1]
    assert counts["pick_gripper"] == 1
    f = sel.filter
    for T, hit in zip(poses, (True, False), strict=True):
        w = held_width(np.linalg.inv(T) @ T0, f.P)
        sol = f._ik("left", T[None])
        free = f.checker.free_branches(
            "left", sol.q[0], sol.ok[0], {"right": f.home["right"]},
            width={"left": min(f.stroke, w + f.motion.pregrasp_clearance), "right": f.stroke},
            T_world_object=T0,
        )  # fmt: skip
        assert free.any() != hit


def test_a_blocked_grasp_turns_about_its_closing_axis_to_a_clear_angle(tmp_path):
    """roll: a pick whose palm hits the bar is turned about its closing axis through the
    pads' centre (the pads stay where they are) to an angle that clears it; a clear grasp
    is left as it is; rolls=1 (the default) turns nothing."""
    from twin.gripper import gripper_geometry

    palm = next((c, h) for n, c, h, _s in gripper_geometry().boxes if n == "palm_col")
    z0 = 0.05 + gripper_geometry().pad_center_z
    path = tmp_path / "bar.xml"
    path.write_text(BAR.format(y=0.45 + 0.025, z=z0 - palm[0][2]))
    sel = Selector(str(path))
    ss = SceneSelection(sel)
    T0 = sel.ctx.scene.task.T_world_object_init
    G = np.linalg.inv(T0) @ np.stack([_down([-0.3, 0.45, z0]), _down([-0.3, 0.45, z0 + 0.12])])
    sc = SceneConfig(rolls=12)
    before = ss.quick_clearance(G, "pick")
    G2, n = ss.roll(G, "pick", sc)
    assert n == 1
    np.testing.assert_allclose(G2[1], G[1])
    assert ss.quick_clearance(G2, "pick")[0] > max(before[0], 0.0)
    pads = np.array([0.0, 0.0, gripper_geometry().pad_center_z, 1.0])
    np.testing.assert_allclose(G2[0] @ pads, G[0] @ pads, atol=1e-9)  # pads in place
    np.testing.assert_allclose(G2[0][:3, 0], G[0][:3, 0], atol=1e-9)  # same closing axis
    assert not np.allclose(G2[0][:3, 2], G[0][:3, 2])  # another approach
    G3, n3 = ss.roll(G, "pick", SceneConfig(rolls=1))
    assert n3 == 0 and np.array_equal(G3, G)


def test_grasps_clearing_the_other_uses_grasps_are_the_compatible_ones(cup):
    """compatible: a grasp is compatible with the other use's grasps when its gripper
    clears at least one of them (grippers_overlap), not when it overlaps all."""
    ss = SceneSelection(cup)
    T0 = cup.ctx.scene.task.T_world_object_init
    p = T0[:3, 3]
    top = np.linalg.inv(T0) @ _down([p[0], p[1], p[2] + 0.17])
    same = top.copy()
    ok = ss.compatible(np.stack([top, same]), (np.stack([top]), np.array([0.05])))
    assert ok.tolist() == [False, False]  # the same grasp twice overlaps itself
    far = top.copy()
    far[:3, 3] -= 0.5 * far[:3, 2]  # 50 cm back along its approach: clear of it
    ok = ss.compatible(np.stack([top, far]), (np.stack([top, top]), np.array([0.05, 0.05])))
    assert ok.tolist() == [False, True]
    assert not ss.compatible(np.zeros((0, 4, 4)), (np.stack([top]), np.array([0.05]))).any()


def test_the_reason_names_overlapping_grippers_when_every_pair_hit(cup):
    """Feasible picks and places whose grippers overlap in every pair (the exact box test,
    not only the coarse spheres) end with a reason that says so."""
    from planner.selection.filter import STAGES
    from planner.selection.select import Selection

    ss = SceneSelection(cup)
    counts = Counter(pick_proposed=96, place_proposed=96, pick_left_ok=5, place_right_ok=5,
                     pairs=25, pairs_overlap=10, pairs_grippers_hit=25)  # fmt: skip
    sel = Selection("t", SCENE, 0, {}, False, n=0, lost={k: 0 for k in STAGES})
    why = ss.reason(sel, counts, {"pick": ["left"], "place": ["right"]})
    assert why.startswith("the grippers overlap on the object in 25 of 25")


def test_a_place_whose_pre_place_is_out_of_reach_is_placed_directly():
    """suite_hard_16: the target stands by the right arm's base, where backing off along
    the approach (pre-place, retreat) leaves the right arm's reach and the left arm's
    pre-places meet the right arm at home. Without direct places nothing is feasible; with
    them (the default, once the places are starved) the chosen place fails the strict check
    only at its pre-poses, and the motion plans the move to the place itself: the plan
    verifies at every 2 ms sample."""
    from planner.api import PlanConfig, Planner
    from planner.motion.verify import verify_plan
    from twin.task import SUITE_DIR

    path = str(SUITE_DIR / "suite_hard_16.xml")
    sel = Selector(path)
    strict = sel.select(SamplerConfig(mode=SCENE, seed=0, scene=SceneConfig(
        max_batches=2, direct_place=False)))  # fmt: skip
    assert not strict.feasible and "place" in strict.reason
    res = Planner(path, selector=sel).run(PlanConfig(alternatives=2, strategy="handover"))
    assert res.ok, res.attempts[-1].reason
    arm = res.plan.roles["receiving"]
    T_pl = np.asarray(res.plan.key_poses["pl"])
    f = sel.filter
    other = next(a for a in ("left", "right") if a != arm)
    sols = f.place_ik(arm, T_pl[None])
    assert f.place_check(arm, other, 0, sols, T_pl).lost == "pl_pre"
    chk = f.place_check(arm, other, 0, sols, T_pl, direct=True)
    assert chk.ok and chk.direct
    assert verify_plan(res.plan, Planner(path, selector=sel).scene).ok


# --- geometric candidates for a starved use ------------------------------------------------
def test_a_starved_use_gets_geometric_candidates_most_of_which_the_labels_pass(cup):
    ss = SceneSelection(cup)
    G = np.tile(np.eye(4), (10, 1, 1))
    rows = {"pick": np.arange(6), "place": 6 + np.arange(4)}
    counts = Counter()
    G2, rows2 = ss.add_geometric(G, rows, {"pick": False, "place": True}, 300, 5, counts)
    assert rows2["pick"].tolist() == rows["pick"].tolist()  # not starved: as it was
    assert rows2["place"][:4].tolist() == rows["place"].tolist()
    n = len(rows2["place"]) - 4
    assert 250 <= n <= 300 and counts["place_geometric"] == n and len(G2) == 10 + n
    R = G2[10:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.tile(np.eye(3), (n, 1, 1)), atol=1e-9)
    G3, _ = ss.add_geometric(G, rows, {"pick": False, "place": True}, 300, 5, Counter())
    np.testing.assert_array_equal(G2, G3)  # same seed, same candidates
    # the closing axes within GEOMETRIC_CONE_DEG of the normal: the labels and the 10 deg
    # pad tilt pass more of them than of the labels' own 20 deg candidates
    from planner.grasp.labels import antipodal_candidates

    wide = antipodal_candidates(cup.labeler.obj, 300, np.random.default_rng(5), cone_deg=20.0)

    def passing(Gs):
        lab = cup.labeler.label(Gs)
        tilt = np.degrees(np.arccos(np.clip(lab.cos_cone, -1.0, 1.0)))
        return int(((lab.reason == 0) & (tilt <= 10.0)).sum())

    assert passing(G2[10:]) > 1.5 * passing(wide) > 0


def test_geometric_candidates_find_the_picks_the_prior_misses():
    """suite_medium_06 (a small object): the prior's picks fit only where the place grasps'
    gripper sits; with the geometric candidates of the starved pick, tuples are feasible."""
    sel = Selector(str(SUITE / "suite_medium_06.xml"))
    on = sel.select(SamplerConfig(mode=SCENE))
    assert on.feasible and on.cf > 0 and on.screen["pick_geometric"] > 0
    off = sel.select(SamplerConfig(mode=SCENE, scene=SceneConfig(geometric=0)))
    assert not off.feasible and "pick_geometric" not in off.screen


def test_the_reason_of_poor_grasps_counts_each_fault(cup, monkeypatch):
    """No pick grasp good enough: the line says how many failed for which fault, the most
    first, and a gripper against the object is not a fixture to move the object away from."""
    ss = SceneSelection(cup)
    c = Counter(pick_proposed=500, pick_sdf=300, pick_grasp=40, pick_grasp_tilt=25,
                pick_grasp_confidence=10, pick_grasp_too_wide=5, place_left_ok=3)  # fmt: skip
    why = ss.reason(None, c, {"pick": ["left"], "place": ["left"]})
    assert why.startswith("no pick grasp is good enough: of the 40 most clear of the scene")
    assert "25 meet its faces tilted, 10 have low confidence, 5 do not fit the gripper" in why
    monkeypatch.setattr(
        ss.s.filter, "blockers", {"pk_collision": Counter({"robot-object: part0": 3})}
    )
    c.update(pick_left_pk_collision=3, pick_grasp=-38)
    why = ss.reason(None, c, {"pick": ["left"], "place": ["left"]})
    assert "blocked on every side by the object itself" in why and "away from" not in why


def test_out_of_reach_only_when_no_arm_reaches_the_grasp_itself(cup):
    """'Out of reach' is said only when no arm has an IK solution at the grasp; grasps in
    reach whose pre-poses are not (a flat part approached from the side: its pre-pick under
    the table) get a line that says so, with the grasps each arm reaches."""
    ss = SceneSelection(cup)
    arms = {"pick": ["left", "right"], "place": ["left", "right"]}
    c = Counter(pick_proposed=384, pick_left_ik=384, pick_right_ik=384, pick_left_ik_grasp=377,
                pick_right_ik_grasp=378, place_left_ok=2)  # fmt: skip
    why = ss.reason(None, c, arms)
    assert "out of reach" not in why and "in reach but not its approach" in why
    assert "left arm 7, right arm 6 reach the grasp" in why and "\n" not in why
    c.update(pick_left_ik_grasp=7, pick_right_ik_grasp=6)  # now none reaches the grasp either
    assert "is out of reach of either arm: 384 of 384" in ss.reason(None, c, arms)


# --- an end no grasp can take --------------------------------------------------------------
#: a box on the table in a closed cage of four walls and a lid (5 mm of room): no gripper
#: gets in; the target free on the table in front of the right arm
CAGED = """<mujoco><worldbody>
<geom name="cage_w" type="box" pos="-0.345 0.55 0.04" size="0.005 0.05 0.04"/>
<geom name="cage_e" type="box" pos="-0.255 0.55 0.04" size="0.005 0.05 0.04"/>
<geom name="cage_s" type="box" pos="-0.3 0.495 0.04" size="0.05 0.005 0.04"/>
<geom name="cage_n" type="box" pos="-0.3 0.605 0.04" size="0.05 0.005 0.04"/>
<geom name="cage_lid" type="box" pos="-0.3 0.55 0.085" size="0.05 0.06 0.005"/>
<body name="object" pos="-0.3 0.55 0.03"><freejoint/><geom type="box" size="0.03 0.04 0.03"/></body>
<body name="target" mocap="true" pos="0.3 0.5 0.04" quat="0.7071 0.7071 0 0"/>
</worldbody></mujoco>"""


def test_a_blocked_end_is_checked_densely_and_named_for_every_strategy(tmp_path):
    """Nothing feasible: each end is checked densely with the exact checks (Reasons.end_check);
    the caged start has no free grasp for either arm, the free target has, and the reason
    says the pick is blocked for every strategy (not the candidates' quality)."""
    path = tmp_path / "caged.xml"
    path.write_text(CAGED)
    sel = Selector(str(path))
    sc = replace(SMALL, strategy="auto", end_candidates=400, direct_candidates=200,
                 placement_poses=24, placement_checked=2)  # fmt: skip
    s = sel.select(SamplerConfig(mode=SCENE, seed=0, scene=sc))
    assert not s.feasible
    assert s.screen["end_pick_grasps"] > 50 and s.screen["end_pick_free_arms"] == 0
    assert s.screen["end_place_free_arms"] >= 1
    assert s.reason.startswith("no feasible tuple: no pick grasp is free for either arm")
    assert "starts with this pick" in s.reason and "ends with this place" not in s.reason
    assert "cage_" in s.reason and "\n" not in s.reason
    from executor.metrics import plan_failure_class

    assert plan_failure_class(s.reason) == "end not graspable"
