"""Strategies of the scene mode: one arm picks and places (`direct`), the handover, and `auto`
(the shorter estimated cycle time). A direct plan runs through the same executor, metrics and
verification as a handover plan: they follow the phases, not a strategy's name."""

import numpy as np
import pytest

from executor.replay import replay_plan
from planner.api import PlanConfig, Planner
from planner.metrics import holding_intervals
from planner.motion.verify import verify_plan
from planner.selection import SamplerConfig, SceneConfig, Selector
from planner.selection.scene import PER_STRATEGY

#: an object beside the right arm, its target beside the left arm: 1.0 m from the base of
#: the arm beside it and 1.8 m from the other's (a UR12e reaches 1.3 m)
APART = """<mujoco><worldbody>
<body name="object" pos="1.0 0.9 0.08"><freejoint/>
<geom type="box" size="0.025 0.025 0.08" mass="0.3"/></body>
<body name="target" mocap="true" pos="-1.0 0.9 0.08"/>
</worldbody></mujoco>"""


@pytest.fixture(scope="module")
def cup():
    return Planner("cup")


def test_a_task_one_arm_can_do_is_planned_direct_and_executes(cup):
    res = cup.run(PlanConfig(seed=0, strategy="direct"))
    assert res.ok, res.reason
    p = res.plan
    arm = p.roles["holding"]
    assert p.settings["strategy"] == "direct" and p.roles["receiving"] == arm
    assert res.selection.best.key_poses.ho is None and "ho" not in p.key_poses
    # one arm holds the object, from the pick to the place; the other never moves
    assert [(a, p.phases[i].stage, p.phases[j].stage) for a, i, j in holding_intervals(p)] == [
        (arm, "pick", "place")
    ]
    other = next(a for a in ("left", "right") if a != arm)
    assert not any(ph.is_motion and other in ph.arms for ph in p.phases)
    # planned from the selection's configurations, nothing re-solved
    assert set(p.config_sources.values()) == {"selection"}
    assert {"prepick", "pk", "pl"} <= set(p.key_configs)
    assert verify_plan(p, cup.scene).ok
    rep = replay_plan(p)
    assert rep.exec_success, rep.note
    # the method's Traj delta and Dur, for one arm: its travel while it holds the object
    assert 0 < p.metrics["traj_delta_rad"] and 0 < p.metrics["dur_s"] < p.duration


def test_auto_takes_the_strategy_with_the_shorter_estimated_cycle(cup):
    res = cup.run(PlanConfig(seed=0, strategy="auto"))
    assert res.ok, res.reason
    est = res.plan.scores["cycle_estimate_s"]
    assert set(est) == {"handover", "direct"}
    assert res.plan.settings["strategy"] == min(est, key=est.get)
    # the other strategy's tuples follow as motion's alternatives, among its first tries
    order = [t.strategy for t in res.selection.tuples]
    assert set(order) == {"handover", "direct"} and len(order) <= 10
    other = next(s for s in order if s != order[0])
    assert order.index(other) <= PER_STRATEGY


def test_the_default_chooses_and_the_methods_modes_hand_over(cup):
    """The scene mode chooses its strategy unless one is named (the cup: one arm does it in
    less time); a named handover hands over; the method's modes can do nothing else."""
    assert PlanConfig().strategy_used == "auto"
    assert PlanConfig(mode="full").strategy_used == "handover"
    sc = SamplerConfig(mode="scene", scene=SceneConfig(strategy="direct"))
    assert PlanConfig(sampler=sc).strategy_used == "direct"  # the sampler's own
    assert PlanConfig(sampler=sc, strategy="handover").sampler_config(0).scene.strategy == (
        "handover"
    )
    res = cup.run(PlanConfig(seed=0, strategy="handover"))
    assert res.ok and res.plan.settings["strategy"] == "handover"
    roles = res.plan.roles
    assert roles["holding"] != roles["receiving"]
    with pytest.raises(ValueError, match="needs mode scene"):
        PlanConfig(mode="full", strategy="direct")
    with pytest.raises(ValueError, match="strategy must be one of"):
        PlanConfig(strategy="juggle")


def test_no_one_arm_tuple_is_one_line_naming_what_removed_them(tmp_path):
    path = tmp_path / "apart.xml"
    path.write_text(APART)
    sc = SceneConfig(strategy="direct", direct_candidates=300, keep=8)
    sel = Selector(str(path)).select(SamplerConfig(mode="scene", seed=0, scene=sc))
    assert not sel.feasible and sel.tuples == []
    assert sel.reason.startswith("no feasible one-arm tuple: ") and "\n" not in sel.reason
    # each arm reaches one end only: its losses are IK, counted per arm
    assert "left arm: ik" in sel.reason and "right arm: ik" in sel.reason


def test_a_handover_plans_metrics_are_unchanged_by_the_generic_definition(cup):
    """Traj delta / Dur as each arm's travel while it holds the object equal the method's
    PK -> HO + RG -> PL on a handover plan."""
    res = cup.run(PlanConfig(seed=0, strategy="handover"))
    p = res.plan
    (h, i_pk, i_hr), (r, i_rg, i_pl) = holding_intervals(p)
    assert (h, r) == (p.roles["holding"], p.roles["receiving"])
    assert (p.phases[i_pk].stage, p.phases[i_hr].stage) == ("pick", "handover")
    assert (p.phases[i_rg].stage, p.phases[i_pl].stage) == ("regrasp", "place")
    dq = sum(
        float(np.abs(np.diff(ph.q[a], axis=0)).sum())
        for a, lo, hi in ((h, i_pk, p.phase_index("grip", "regrasp")), (r, i_rg, i_pl))
        for ph in p.phases[lo:hi]
        if ph.is_motion and a in ph.arms
    )
    assert p.metrics["traj_delta_rad"] == pytest.approx(dq, abs=1e-9)


def test_a_task_that_needs_the_handover_still_gets_one_under_auto(tmp_path):
    path = tmp_path / "apart.xml"
    path.write_text(APART)
    res = Planner(path).run(PlanConfig(seed=0, strategy="auto"))
    assert res.ok, res.reason
    p = res.plan
    assert p.settings["strategy"] == "handover"
    assert p.roles["holding"] != p.roles["receiving"]
    assert {t.strategy for t in res.selection.tuples} == {"handover"}


def test_the_command_lines_plan_options_reach_the_plan_config():
    """--strategy, --profile and --depth-files as both command lines parse them."""
    import argparse

    from planner.__main__ import plan_config
    from planner.strategies import add_plan_options

    p = argparse.ArgumentParser()
    add_plan_options(p)
    for k, v in dict(mode="scene", k=3, mcmc=5, pairs=200, seed=0, attempts=None,
                     threads=1).items():  # fmt: skip
        p.add_argument(f"--{k}", default=v)
    cfg = plan_config(p.parse_args([]))
    assert cfg.strategy_used == "auto" and cfg.motion is None and cfg.perception == "truth"
    cfg = plan_config(p.parse_args(["--strategy", "handover", "--profile", "fast",
                                    "--depth-files", "some/dir"]))  # fmt: skip
    assert cfg.strategy_used == "handover" and cfg.motion.profile == "fast"
    assert cfg.motion.blend and cfg.perception == "cameras" and cfg.depth_files == "some/dir"
