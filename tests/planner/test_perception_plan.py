"""Planning from the cameras (PlanConfig(perception="cameras")): the object's initial pose as
the cell's two simulated depth cameras see it (twin.perceive_cameras), planned from, executed
in the twin (which runs the truth), and recorded beside the true pose."""

import numpy as np
import pytest

from executor.replay import replay_plan
from planner.api import PlanConfig, plan
from planner.plan import read_plan


@pytest.fixture(scope="module")
def from_cameras(tmp_path_factory):
    res = plan("cup", PlanConfig(seed=0, perception="cameras"))
    assert res.ok, res.reason
    path = res.write(tmp_path_factory.mktemp("cameras") / "plan.json")
    return res, read_plan(path)


def test_the_cup_planned_from_the_cameras_executes(from_cameras):
    res, p = from_cameras
    sc = p.scores["perception"]
    assert p.settings["perception"] == "cameras" and sc["source"] == "cameras"
    # the planner planned from the estimate, not from the file's pose
    T_est = np.array(sc["T_world_object_estimate"])
    assert np.allclose(T_est, res.perception.T_world_object)
    assert sc["pos_err_mm"] < 5.0 and sc["angle_err_deg"] < 3.0 and sc["fitness"] > 0.5
    rep = replay_plan(p)
    assert rep.exec_success, rep.note


def test_the_recording_shows_what_the_cameras_saw(from_cameras, tmp_path):
    from rerun.chunk import RrdReader

    from executor.recording import Recorder

    _, p = from_cameras
    assert p.source.with_suffix(".perception.npz").exists()
    rec = Recorder(tmp_path / "rec.rrd", p)
    rec.close()
    assert rec.error is None
    paths = {c.entity_path for c in RrdReader(str(tmp_path / "rec.rrd")).stream().to_chunks()}
    assert {"/world/perception/cloud", "/world/perception/estimate"} <= paths
    assert any(x.startswith("/perception/depth/") for x in paths)


def test_an_unknown_perception_is_refused():
    with pytest.raises(ValueError, match="perception must be one of"):
        PlanConfig(perception="lidar")


def test_a_plan_from_the_cameras_is_rehearsed_where_the_cameras_saw_the_object(from_cameras):
    """The rehearsal's twin starts the object at the plan's estimate, not at the task file's
    pose (a real cell knows only the estimate); a plan from the file's pose keeps the file's."""
    import dataclasses

    from executor.rehearse import Rehearser
    from twin.task import load_task

    _, p = from_cameras
    T_est = np.array(p.scores["perception"]["T_world_object_estimate"])
    T_file = load_task("cup").T_world_object_init
    assert not np.allclose(T_est, T_file)  # the estimate is off by a fraction of a millimetre
    tw = Rehearser().twin_for(p)
    assert np.allclose(tw.scene.task.T_world_object_init, T_est)
    r = Rehearser()(p)
    assert r.ok, r.reason
    truth = dataclasses.replace(p, settings={k: v for k, v in p.settings.items()
                                             if k != "perception"})  # fmt: skip
    assert np.allclose(Rehearser().twin_for(truth).scene.task.T_world_object_init, T_file)
