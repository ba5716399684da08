"""Failure paths of motion generation: near-singular paths, OMPL failures at the CLI."""

import numpy as np

import planner.__main__ as cli
from planner.api import EXIT_MOTION
from planner.kinematics import AnalyticIK, fk_np
from planner.motion import MotionError, SequencePlanner
from planner.motion.cartesian import CartesianError, track_line
from planner.motion.keyconfig import IKRefiner
from planner.motion.timing import time_path
from twin.cell import UR12E_VMAX
from twin.scene import build_scene


def test_cartesian_path_through_a_near_singular_configuration():
    """Wrist nearly singular (wrist_2 = 1 mrad): tracking stays bounded or fails cleanly."""
    scene = build_scene("cup")
    arm = "left"
    q0 = np.array([0.2, -1.4, 1.6, -1.8, 1e-3, 0.3])
    T_wb = scene.cell.T_world_base(arm)
    T1 = fk_np(q0[None], T_wb, scene.cell.T_flange_grasp)[0]
    T0 = T1.copy()
    T0[:3, 3] -= 0.05 * T1[:3, 2]  # 5 cm back along the approach, through the singularity
    ref = IKRefiner(scene, arm)
    qpos = scene.model.key("home").qpos.copy()
    # start configuration reaching T0: the analytic branch nearest q0
    sol = AnalyticIK(scene.cell.T_flange_grasp).solve((np.linalg.inv(T_wb) @ T0)[None], q0[None])
    cands = sol.q[0][sol.ok[0]]
    q_start = cands[np.argmin(np.abs(cands - q0).sum(1))]
    try:
        W = track_line(ref, qpos, q_start, T0, T1, "near singular")
    except CartesianError as e:
        assert "near singular" in str(e)  # a clear, named failure is acceptable
        print(f"tracking refused: {e}")
        return
    print(f"tracked through the near-singular wrist: {len(W)} waypoints")
    assert np.all(np.isfinite(W)) and np.abs(np.diff(W, axis=0)).max() <= 0.1
    tr = time_path(W, 0.5 * UR12E_VMAX, np.full(6, 3.0))
    assert np.all(np.isfinite(tr.q)) and np.abs(tr.qd).max() <= 0.5 * UR12E_VMAX.max() + 1e-9
    T_end = fk_np(W[-1][None], T_wb, scene.cell.T_flange_grasp)[0]
    assert np.linalg.norm(T_end[:3, 3] - T1[:3, 3]) < 1e-3


def test_motion_failure_exits_3_and_writes_nothing(tmp_path, monkeypatch, capsys):
    """A selection that succeeds (fixed feasible tuple) followed by a motion failure."""
    import json
    from pathlib import Path

    from planner.handoff import ChosenTuple, KeyPoses
    from planner.selection import Selection, Selector

    kp = json.loads((Path(__file__).parent / "data" / "cup_tuple.json").read_text())["key_poses"]
    chosen = ChosenTuple(KeyPoses.of(kp), ("left", "right"), confidence=(0.9, 0.9))

    def fake_select(self, cfg, log=None):
        return Selection(
            task="cup",
            mode=cfg.mode,
            seed=cfg.seed,
            settings={},
            feasible=True,
            tuples=[chosen],
            energies={"smooth": 5.0, "regrasp": 0.0},
            cf=1,
            n=cfg.pairs,
            timings={"total_s": 0.1, "sample_s": 0.1, "filter_s": 0.0, "context_s": 0.0},
        )

    def fail(self, chosen):
        raise MotionError("segment 'left lift -> handover': OMPL RRTConnect found no path in 2.0 s")

    monkeypatch.setattr(Selector, "select", fake_select)
    monkeypatch.setattr(SequencePlanner, "plan", fail)
    out = tmp_path / "plan.json"
    rc = cli.main(["plan", "cup", "--pairs", "8", "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == EXIT_MOTION
    assert "left lift -> handover" in err and "no path" in err
    assert not out.exists() and not out.with_suffix(".npz").exists()
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_tracking_halves_its_step_through_a_near_singular_wrist():
    """A 5 cm approach along the tool axis ending 10 mrad from the wrist singularity: at
    5 mm steps the wrist turns > 0.1 rad per step (the old 'joint jump' failure); with the
    step halved where it does, the joints move <= 0.1 rad per waypoint and the tool stays on
    the line at every waypoint, ending at the target."""
    from planner.motion.cartesian import line_pose
    from planner.motion.keyconfig import POS_TOL, model_grasp_pose

    scene = build_scene("cup")
    arm = "left"
    q1 = np.array([0.2, -1.4, 1.6, -1.8, 0.01, 0.3])
    T_wb = scene.cell.T_world_base(arm)
    T1 = fk_np(q1[None], T_wb, scene.cell.T_flange_grasp)[0]
    T0 = T1.copy()
    T0[:3, 3] -= 0.05 * T1[:3, 2]
    sol = AnalyticIK(scene.cell.T_flange_grasp).solve((np.linalg.inv(T_wb) @ T0)[None], q1[None])
    cands = sol.q[0][sol.ok[0]]
    q_start = cands[np.argmin(np.abs(cands - q1).sum(1))]
    ref = IKRefiner(scene, arm)
    qpos = scene.model.key("home").qpos.copy()
    try:
        track_line(ref, qpos, q_start, T0, T1, "fixed step", max_halvings=0)
        raise AssertionError("expected the fixed 5 mm step to jump")
    except CartesianError as e:
        assert "joint jump near a singularity" in str(e)
    W = track_line(ref, qpos, q_start, T0, T1, "halved")
    assert np.abs(np.diff(W, axis=0)).max() <= 0.1
    assert len(W) > 11  # denser than the 5 mm steps where the wrist turns fast
    a, b = T0[:3, 3], T1[:3, 3]
    for q in W:
        p = model_grasp_pose(scene, arm, q)[:3, 3]
        lam = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        assert np.linalg.norm(p - (a + lam * (b - a))) <= 2 * POS_TOL
    assert np.linalg.norm(model_grasp_pose(scene, arm, W[-1])[:3, 3] - b) <= POS_TOL
    assert np.allclose(line_pose(T0, T1, 1.0), T1)
