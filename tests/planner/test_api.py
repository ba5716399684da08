"""The planning API: one call from task to plan; the filter's configurations are the plan's;
the plan names its task file and refuses it once the file changed."""

import shutil

import numpy as np
import pytest

from planner.api import PlanConfig, Planner, plan
from planner.plan import PlanError, plan_task, read_plan
from twin.task import TASK_DIR


@pytest.fixture(scope="module")
def t_brick_copy(tmp_path_factory):
    """A plain copy of a built-in task in another folder (not findable by name)."""
    path = tmp_path_factory.mktemp("tasks") / "my_brick.xml"
    shutil.copy(TASK_DIR / "t_brick.xml", path)
    return path


@pytest.fixture(scope="module")
def planned(t_brick_copy):
    planner = Planner(t_brick_copy)
    res = planner.run(PlanConfig(seed=0, attempts=2, strategy="handover"))
    assert res.ok, res.reason
    return planner, res


def test_plan_names_its_task_file_and_is_refused_when_it_changed(planned, t_brick_copy, tmp_path):
    _, res = planned
    p = read_plan(res.write(tmp_path / "plan.json"))
    assert p.task == "my_brick" and p.task_path == str(t_brick_copy.resolve())
    assert plan_task(p).path == t_brick_copy  # loaded from the file, not by name
    assert (tmp_path / "plan.trace.npz").exists()
    changed = tmp_path / "changed.xml"
    shutil.copy(t_brick_copy, changed)
    p.task_path = str(changed)
    changed.write_text(changed.read_text().replace("</mujoco>", "<!-- edited --></mujoco>"))
    with pytest.raises(PlanError, match="changed since the plan was made"):
        plan_task(p)


def _wrapped(a, b) -> float:
    d = np.asarray(a, float) - np.asarray(b, float)
    return float(np.abs((d + np.pi) % (2 * np.pi) - np.pi).max())


#: a plan's key configurations and the tuple's configuration each must equal
PLAN_POSES = {"prepick": "prepick", "pk": "pk", "ho": "ho", "prerg": "prerg", "rg": "rg",
              "preplace": "preplace", "pl": "place"}  # fmt: skip


def check_chosen_once(res) -> int:
    """Every key configuration the plan visits is the selected tuple's (refined on the
    model, within 0.02 rad) unless the plan lists it as solved by motion, with a fallback
    recorded for it; -> how many were compared."""
    p = res.plan
    t = res.selection.tuples[p.scores["tuple_rank"]]
    fell = {f["what"] for f in p.fallbacks}
    compared = 0
    for key, pose in PLAN_POSES.items():
        if key not in p.key_configs:
            continue
        arm, q_sel = t.config(pose)
        src = p.config_sources.get(pose)
        if src == "selection":
            assert q_sel is not None, pose
            assert _wrapped(q_sel, p.key_configs[key][arm]) < 0.02, (pose, src)
            compared += 1
        else:  # solved by motion: only where the tuple gave none, or a recorded fallback
            assert src == "motion", (pose, src)
            assert q_sel is None or pose in fell or "rg" in fell, (pose, p.fallbacks)
    return compared


def test_motion_plans_from_the_configurations_the_filter_checked(planned):
    """Key configurations are chosen once: the selection filter's branches are the plan's
    (refined on the model by at most a few mrad), for every pose motion visits."""
    _, res = planned
    assert check_chosen_once(res) >= 6


@pytest.mark.parametrize(
    "task, strategy, poses",
    [("cup", "handover", 6), ("bridge_brick", "handover", 6), ("t_brick", "direct", 4)],
)
def test_the_built_in_tasks_plan_from_the_chosen_configurations(task, strategy, poses):
    """A handover visits PK, HO, RG, PL and their pre-poses; one arm PK, PL and theirs."""
    res = plan(task, PlanConfig(seed=0, strategy=strategy))
    assert res.ok, res.reason
    assert res.plan.settings["strategy"] == strategy
    assert check_chosen_once(res) >= poses


def test_a_plan_config_motion_is_used_not_ignored():
    """Planner.run(cfg) plans with cfg.motion: the filter and the motion are rebuilt on it."""
    from planner.handoff import MotionConfig

    planner = Planner("cup")
    m = MotionConfig(pregrasp_offset=0.12)
    planner.use_motion(m)
    assert planner.motion is m and planner.selector.filter.motion is m
    assert planner.sequence.cfg is m
    planner.use_motion(MotionConfig(pregrasp_offset=0.12))  # equal: nothing rebuilt
    assert planner.motion is m


def test_attempts_record_every_try_and_failure_reason():
    res = plan("t_brick", PlanConfig(mode="noebm", pairs=4, attempts=2, alternatives=0))
    assert [a.seed for a in res.attempts if a.stage == "selection"] == [0, 1]
    if not res.ok:
        assert res.reason and "\n" not in res.reason
        assert res.exit_code in (3, 4)


def test_bad_config_is_one_clear_error():
    with pytest.raises(ValueError, match="mode must be one of"):
        PlanConfig(mode="fastest")
