"""Every MJCF and task compiles without a MuJoCo warning and steps 1 s under control noise."""

import warnings

import mujoco
import numpy as np
import pytest

from link.protocol import PERIOD_S
from link.resources import MJCF_DIR
from twin.scene import build_scene
from twin.task import BUILTIN_TASKS

MODELS = [
    MJCF_DIR / "ur12e" / "ur12e.xml",
    MJCF_DIR / "ur12e" / "scene.xml",
    MJCF_DIR / "gripper" / "gripper.xml",
    MJCF_DIR / "cell" / "cell.xml",
]
MODELS += [MJCF_DIR / "tasks" / f"{t}.xml" for t in BUILTIN_TASKS]


def _step_with_noise(m: mujoco.MjModel, seconds: float = 1.0) -> mujoco.MjData:
    d = mujoco.MjData(m)
    if m.nkey:
        mujoco.mj_resetDataKeyframe(m, d, 0)
    rng = np.random.default_rng(0)
    lo, hi = m.actuator_ctrlrange.T if m.nu else (np.zeros(0), np.zeros(0))
    base = d.ctrl.copy()
    for _ in range(int(seconds / m.opt.timestep)):
        if m.nu:
            noise = 0.02 * (hi - lo) * rng.standard_normal(m.nu)
            d.ctrl[:] = np.clip(base + noise, lo, hi)
        mujoco.mj_step(m, d)
    return d


def _assert_clean(m, d):
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    bad = {
        mujoco.mjtWarning(i).name: int(d.warning[i].number)
        for i in range(len(d.warning))
        if d.warning[i].number
    }
    assert not bad, f"MuJoCo warnings: {bad}"


@pytest.mark.parametrize("path", MODELS, ids=lambda p: p.name)
def test_model_compiles_and_steps(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = mujoco.MjModel.from_xml_path(str(path))
    _assert_clean(m, _step_with_noise(m))


@pytest.mark.parametrize("task", BUILTIN_TASKS)
def test_cell_with_task_compiles_and_steps(task):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scene = build_scene(task)
    m = scene.model
    # one physics step of the twin is one servo period (cell.xml's timestep)
    assert m.opt.timestep == PERIOD_S and m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.nu == 2 * 13  # per arm: 6 position servos, 6 velocity feed-forwards, 1 gripper
    d = _step_with_noise(m)
    _assert_clean(m, d)
    # the object stayed on the table and no robot geom penetrates the scene at home
    assert d.xpos[scene.object_body][2] > -0.01


def test_home_is_collision_free():
    scene = build_scene("bridge_brick")
    m = scene.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    robot = set(np.concatenate([a.body_ids for a in scene.arms.values()]).tolist())
    hits = [
        (m.geom(c.geom1).name, m.geom(c.geom2).name)
        for c in d.contact
        if m.geom_bodyid[c.geom1] in robot or m.geom_bodyid[c.geom2] in robot
    ]
    assert not hits, hits
