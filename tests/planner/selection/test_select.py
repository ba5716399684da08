"""Selection end to end on small batches: determinism, modes, infeasible targets."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planner.selection import MODES, SamplerConfig, Selector

ROOT = Path(__file__).resolve().parents[3]
SMALL = dict(pairs=48, k=2, mcmc=2)


@pytest.fixture(scope="module")
def cup():
    return Selector("cup")


def test_same_seed_same_selection(cup):
    a = cup.select(SamplerConfig(seed=3, **SMALL))
    b = cup.select(SamplerConfig(seed=3, **SMALL))
    c = cup.select(SamplerConfig(seed=4, **SMALL))
    assert a.cf == b.cf and a.mean_terms == b.mean_terms and len(a.tuples) == len(b.tuples)
    for x, y in zip(a.tuples, b.tuples, strict=True):
        assert all(np.array_equal(x.key_poses.as_dict()[k], y.key_poses.as_dict()[k])
                   for k in ("pk", "ho", "rg", "pl"))  # fmt: skip
    assert a.mean_terms != c.mean_terms


@pytest.mark.parametrize("mode", MODES)
def test_every_mode_runs_and_reports(cup, mode):
    s = cup.select(SamplerConfig(mode=mode, seed=0, **SMALL))
    assert s.mode == mode and s.n == SMALL["pairs"]
    from planner.selection.filter import STAGES

    assert sum(s.lost[k] for k in STAGES) + s.cf == s.n  # CF: collision-free tuples
    later = s.lost["pk_grasp"] + s.lost["pl_grasp"] + s.lost["low_confidence"]
    assert later <= s.cf and s.feasible == (later < s.cf)
    assert set(s.timings) >= {"sample_s", "filter_s", "total_s"}
    if s.feasible:
        # every configuration motion visits, as the filter checked it
        assert set(s.best.q) == {"prepick", "pk", "ho", "prerg", "rg", "pl", "preplace",
                                 "place"}  # fmt: skip
        assert 0.0 <= s.confidence["pk"] <= 1.0 and 0.0 <= s.confidence["pl"] <= 1.0
        T = s.best.key_poses.pk
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)


def test_guidance_moves_the_handover_into_its_region(cup):
    e_no = cup.select(SamplerConfig(mode="noebm", seed=1, **SMALL)).mean_terms
    e_full = cup.select(SamplerConfig(mode="full", seed=1, **SMALL)).mean_terms
    # noebm leaves HO where it was sampled; full pulls PK/PL out of the scene
    assert e_full["grasp_collision"] <= e_no["grasp_collision"]


UNREACHABLE = """<mujoco><worldbody>
<body name="object" pos="-0.3 0.6 0.03"><freejoint/><geom type="box" size="0.03 0.03 0.03"/></body>
<body name="target" mocap="true" pos="0 0.95 1.45" quat="0.7071 0.7071 0 0"/>
</worldbody></mujoco>"""


def test_unreachable_target_says_why(tmp_path):
    path = tmp_path / "far_target.xml"
    path.write_text(UNREACHABLE)
    s = Selector(str(path)).select(SamplerConfig(seed=0, **SMALL))
    assert not s.feasible and s.cf == 0
    assert "no feasible tuple" in s.reason and "pl_ik" in s.reason
    assert s.lost["pl_ik"] > 0
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "planner",
            "select",
            str(path),
            "--pairs",
            "16",
            "--k",
            "1",
            "--mcmc",
            "1",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 4, r.stderr
    assert "no feasible tuple" in r.stdout and "Traceback" not in r.stderr


def test_reorientbot_baseline_combines_consistently(cup):
    from planner.selection.baseline import ReorientBotBaseline

    base = ReorientBotBaseline(cup.ctx, cup.prior, n=24, check_top=200, disc=cup.disc)
    r = base.run(seed=0)
    assert r.combinations == 24**3
    assert r.checked == min(200, r.ik_feasible) and 0 <= r.cf <= r.checked
    assert r.key_poses is not None, "no collision-free combination among the best 200"
    kp = r.key_poses
    task = cup.ctx.scene.task
    # the object where the holding arm carries it == where the receiving arm expects it
    obj_ho = kp.ho @ np.linalg.inv(kp.pk) @ task.T_world_object_init
    obj_rg = kp.rg @ np.linalg.inv(kp.pl) @ task.T_world_object_target
    np.testing.assert_allclose(obj_ho, obj_rg, atol=1e-6)  # float32 grasps, re-orthonormalised
    again = ReorientBotBaseline(cup.ctx, cup.prior, n=24, check_top=200, disc=cup.disc).run(seed=0)
    assert again.score == r.score and again.cf == r.cf


def test_pad_tilt_limit_rejects_grasps_that_would_turn_the_object(cup):
    loose = cup.select(SamplerConfig(seed=0, max_pad_tilt_deg=90.0, **SMALL))
    none = cup.select(SamplerConfig(seed=0, max_pad_tilt_deg=0.0, **SMALL))
    assert loose.cf == none.cf > 0  # same tuples survive the exact filter
    assert none.lost["pk_grasp"] == none.cf and not none.feasible  # no face is exactly flat
    assert none.settings["max_pad_tilt_deg"] == 0.0


def test_survivors_can_wait_at_their_pre_regrasp_pose():
    from planner.handoff import MotionConfig, held_width
    from planner.motion.collision import Held

    sel = Selector("t_brick")
    f = sel.filter
    # seed 6: without the pre-regrasp check the chosen tuple's receiving arm could not wait
    # backed off from RG (none of its IK branches there is collision-free)
    s = sel.select(SamplerConfig(seed=6))
    assert s.feasible
    kp = s.best.key_poses
    H, R = sel.ctx.holding, sel.ctx.receiving
    task = sel.ctx.scene.task
    G_pk = np.linalg.inv(kp.pk) @ task.T_world_object_init
    G_pl = np.linalg.inv(kp.pl) @ task.T_world_object_target
    prerg = kp.rg.copy()
    prerg[:3, 3] -= MotionConfig.pregrasp_offset * kp.rg[:3, 2]
    sol = f._ik(R, prerg[None])
    width = {H: held_width(G_pk, f.P), R: min(f.stroke, held_width(G_pl, f.P) + f.clearance)}
    q_ho = np.array(s.best.q["ho"])
    free = f.checker.free_branches(R, sol.q[0], sol.ok[0], {H: q_ho}, width=width,
                                   held=Held(H, G_pk))  # fmt: skip
    assert free.any()
