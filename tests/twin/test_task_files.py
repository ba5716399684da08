"""Bad task files: one line naming the file and the problem, exit code 2, no traceback."""

import subprocess
import sys
from pathlib import Path

import pytest

from twin.task import BUILTIN_TASKS, TaskError, load_task

ROOT = Path(__file__).resolve().parents[2]
GOOD_OBJECT = (
    '<body name="object" pos="0 0.5 0.05"><freejoint/>'
    '<geom type="box" size="0.03 0.03 0.03"/></body>'
)
GOOD_TARGET = '<body name="target" mocap="true" pos="0.3 0.5 0.05"/>'

BAD = {
    "no_object": (
        f"<mujoco><worldbody>{GOOD_TARGET}</worldbody></mujoco>",
        "no body named 'object'",
    ),
    "two_objects": (
        f"<mujoco><worldbody>{GOOD_OBJECT}{GOOD_OBJECT}{GOOD_TARGET}</worldbody></mujoco>",
        "2 bodies named 'object'",
    ),
    "no_target": (
        f"<mujoco><worldbody>{GOOD_OBJECT}</worldbody></mujoco>",
        "no body named 'target'",
    ),
    "missing_mesh": (
        '<mujoco><asset><mesh name="m" file="nowhere.stl"/></asset>'
        f"<worldbody>{GOOD_OBJECT}{GOOD_TARGET}</worldbody></mujoco>",
        "mesh file 'nowhere.stl' not found",
    ),
    "malformed_xml": ("<mujoco><worldbody><body name='object'></worldbody>", "malformed XML"),
    "off_table": (
        f"<mujoco><worldbody>{GOOD_OBJECT.replace('0 0.5 0.05', '3 0.5 0.05')}{GOOD_TARGET}"
        "</worldbody></mujoco>",
        "off the table",
    ),
    "second_free_body": (
        f"<mujoco><worldbody>{GOOD_OBJECT}{GOOD_TARGET}"
        '<body name="spare" pos="0.2 0.5 0.05"><freejoint/>'
        '<geom type="box" size="0.02 0.02 0.02"/></body></worldbody></mujoco>',
        "body 'spare' has a free joint: fixtures must be static",
    ),
    "hinged_fixture": (
        f"<mujoco><worldbody>{GOOD_OBJECT}{GOOD_TARGET}"
        '<body name="door" pos="0.3 0.8 0.1"><joint type="hinge" axis="0 0 1"/>'
        '<geom type="box" size="0.1 0.01 0.1"/></body></worldbody></mujoco>',
        "body 'door' has a hinge joint: fixtures must be static",
    ),
    "too_big": (
        f"<mujoco><worldbody>{GOOD_OBJECT.replace('0.03 0.03 0.03', '0.2 0.2 0.2')}{GOOD_TARGET}"
        "</worldbody></mujoco>",
        "wider than the gripper stroke",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_task_refused_in_one_line(tmp_path, case):
    text, problem = BAD[case]
    path = tmp_path / f"{case}.xml"
    path.write_text(text)
    with pytest.raises(TaskError, match=problem):
        load_task(path)
    out = tmp_path / "out.png"
    r = subprocess.run(
        [sys.executable, "-m", "twin", "snapshot", str(path), "-o", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert str(path) in lines[0] and problem in lines[0]
    assert "Traceback" not in r.stderr + r.stdout
    assert not out.exists()


def test_good_minimal_task_loads(tmp_path):
    path = tmp_path / "ok.xml"
    path.write_text(f"<mujoco><worldbody>{GOOD_OBJECT}{GOOD_TARGET}</worldbody></mujoco>")
    task = load_task(path)
    assert task.name == "ok" and task.difficulty == "unspecified"


@pytest.mark.parametrize("name", BUILTIN_TASKS)
def test_builtin_tasks_need_reorientation(name):
    task = load_task(name)
    assert task.reorientation_deg >= 90.0 - 1e-3
    assert task.difficulty in ("easy", "medium", "hard")
    assert 0.1 < task.object_mass < 0.6


def test_builtin_generator_writes_the_committed_models(tmp_path):
    """twin.builtin_tasks (MjSpec) regenerates the three task files as the same models as the
    committed ones (their text is the earlier writer's, kept)."""
    import mujoco

    from tests.twin.model_arrays import model_diffs
    from twin.builtin_tasks import main
    from twin.task import TASK_DIR

    main(tmp_path)
    for name in BUILTIN_TASKS:
        new = mujoco.MjModel.from_xml_path(str(tmp_path / f"{name}.xml"))
        old = mujoco.MjModel.from_xml_path(str(TASK_DIR / f"{name}.xml"))
        assert model_diffs(new, old) == [], name
        assert load_task(tmp_path / f"{name}.xml").difficulty == load_task(name).difficulty
