"""Grip stability margins (planner.selection.stability) on a bar of known geometry, and the
scene mode's ranking term on a real selection."""

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from planner.grasp.labels import GraspLabeler, frame_from_axes
from planner.grasp.objects import from_trimesh_parts
from planner.selection.stability import (
    GRAVITY,
    GripModel,
    grasp_margins,
    stability_penalty,
)
from twin.gripper import gripper_geometry

GRIP = GripModel(force_n=100.0, mu=1.0, mu_torsion=0.005, accel=3.0)


@pytest.fixture(scope="module")
def bar():
    """A 30 x 40 x 300 mm bar, long along z, its centre of mass at the origin."""
    box = trimesh.creation.box(extents=(0.03, 0.04, 0.3))
    return GraspLabeler(from_trimesh_parts("bar", [box], 0.5))


def grasp(at_z: float, approach=(0.0, 1.0, 0.0), closing=(1.0, 0.0, 0.0)) -> np.ndarray:
    """A grasp closing along `closing` on the bar's faces, its pads centred at z = at_z."""
    R = frame_from_axes(np.array([closing], float), np.array([approach], float))[0]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.array([0.0, 0.0, at_z]) - R[:, 2] * gripper_geometry().pad_center_z
    return T


def test_a_grasp_far_from_the_centre_of_mass_has_the_smaller_torque_margin(bar):
    G = np.stack([grasp(0.0), grasp(0.1)])
    m = grasp_margins(bar, G, np.zeros(3), 0.5, GRIP)
    # held at the centre of mass: no lever for gravity, the margin is as large as it gets
    assert m["arm"][0] < 1e-3 and m["arm"][1] == pytest.approx(0.1, abs=2e-3)
    assert m["torque"][0] > 100 * m["torque"][1]
    # the same pads, the same patch: the capacity is the same, the load 0.5 kg x 12.81 m/s^2
    # x 0.1 m; the patch covers the whole pad (the bar is wider than the pad)
    assert m["contact_area"][1] == pytest.approx(1.0)
    cap = 2 * GRIP.force_n * (GRIP.mu_torsion + GRIP.mu * m["lever"][1])
    assert m["torque"][1] == pytest.approx(cap / (0.5 * (GRAVITY + GRIP.accel) * m["arm"][1]))
    # the friction margin is the object's, whatever the grasp
    assert m["friction"] == pytest.approx(2 * 100.0 / (0.5 * (GRAVITY + 3.0)))


def test_a_sliver_of_contact_has_no_lever_and_the_heavier_object_less_margin(bar):
    geo = gripper_geometry()
    # the pad's edge just over the bar's end: a sliver of the pad touches it
    edge = 0.15 + geo.pad_half_size[2] * 0.8
    G = np.stack([grasp(0.1), grasp(edge)])
    m = grasp_margins(bar, G, np.zeros(3), 0.5, GRIP)
    assert m["contact_area"][1] < 0.3 < m["contact_area"][0]
    assert m["lever"][1] < 0.5 * m["lever"][0]
    heavy = grasp_margins(bar, G, np.zeros(3), 1.0, GRIP)
    assert heavy["torque"] == pytest.approx(m["torque"] / 2)


def test_the_penalty_is_zero_above_the_target_and_one_at_no_margin():
    assert stability_penalty(np.array([0.0, 1.5, 3.0, 30.0]), 3.0) == pytest.approx(
        [1.0, 0.5, 0.0, 0.0]
    )


def test_the_gripper_model_is_the_twins():
    g = GripModel.from_gripper()
    assert g.force_n == gripper_geometry().max_force and g.mu == 1.0 and g.mu_torsion == 0.005


@pytest.fixture(scope="module")
def cup_selector():
    from planner.selection import Selector

    return Selector("cup")


def test_the_scene_selection_ranks_by_the_margin_when_asked(cup_selector):
    """The cup's selection reports its chosen tuple's margins; with the stability term
    dominating the ranking, the chosen tuple is the feasible one with the largest margin."""
    from planner.selection.sampler import SamplerConfig

    cfg = SamplerConfig(mode="scene", seed=0)
    plain = cup_selector.select(cfg)
    assert plain.feasible and plain.extra["grip"]["torque"] > 1.0
    strict = replace(cfg, scene=replace(cfg.scene, w_stability=1e4, stability_margin=1e3))
    sel = cup_selector.select(strict)
    run = cup_selector._scene.last_run
    feasible = [t.grip["torque"] for t in run.tuples if t.ok and t.grip]
    assert sel.extra["grip"]["torque"] == pytest.approx(max(feasible))
    assert max(feasible) > min(feasible)  # the term had something to choose between


def test_the_stability_benchmark_sets_margins_beside_outcomes():
    from benchmarks.stability import markdown, summarize

    rows = [{"case": "t:0", "rank": 0, "strategy": "handover", "torque": 2.0, "contact_pct": 12,
             "outcome": "slipped in the hand"},
            {"case": "t:0", "rank": 1, "strategy": "handover", "torque": 9.0, "contact_pct": 50,
             "outcome": "executes"},
            {"case": "t:0", "rank": 2, "strategy": "direct", "torque": 5.0, "contact_pct": 30,
             "outcome": "no motion"}]  # fmt: skip
    s = summarize(rows, 3.0)
    assert (s["executed"], s["failed"], s["failed_below_target"]) == (1, 1, 1)
    assert s["torque_median_failed"] == 2.0 and s["failures"] == {"slipped in the hand": 1}
    md = markdown({"command": "c", "commit": "x", "date": "d", "ranks": 3, "target": 3.0,
                   "summary": s, "rows": rows})  # fmt: skip
    assert "1 of the 1 failed tuples, 0 of the 1 executed" in md
    assert "| t:0 | 2 | direct | 5.0 | 30 | no motion |" in md
