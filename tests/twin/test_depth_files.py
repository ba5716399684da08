"""The perception's real-camera input (twin.depth_files): a depth set written and read back,
the object's pose from recorded files, a plan from them, and one clear line for bad input."""

import subprocess
import sys

import numpy as np
import pytest
import yaml
from PIL import Image

from twin.depth_files import INDEX, read_depth_set, record, write_depth_set
from twin.perceive_cameras import object_symmetries, pose_errors
from twin.task import load_task


@pytest.fixture(scope="module")
def cup_set(tmp_path_factory):
    """The twin's two cameras looking at the cup, with their noise model, as files."""
    return record("cup", tmp_path_factory.mktemp("depth") / "cup")


def test_a_recorded_set_reads_back_as_its_cameras_and_images(cup_set, tmp_path):
    from twin.cameras import CameraRig
    from twin.scene import build_scene

    cams, depths = read_depth_set(cup_set)
    scene = build_scene("cup")
    assert [c.name for c in cams] == [c.name for c in scene.cell.cameras]
    for c, ref in zip(cams, scene.cell.cameras, strict=True):
        assert (c.width, c.height) == (ref.width, ref.height)
        assert c.fx == pytest.approx(ref.fx) and c.cx == pytest.approx(ref.cx)
        assert np.allclose(c.T_world_cam, ref.T_world_cam, atol=1e-9)
    # written and read again: the same images to the depth unit (1 mm)
    write_depth_set(tmp_path / "again", cams, depths)
    _, again = read_depth_set(tmp_path / "again")
    for a, b in zip(depths, again, strict=True):
        assert a.dtype == np.float32 and np.array_equal(a, b)
    # the images are what the camera sees: exact depth rounded to 1 mm, noise aside
    with CameraRig(scene) as rig:
        from twin.perceive_cameras import _home_data

        exact = rig.depth(_home_data(scene), rig.cameras[0])
    both = (exact > 0) & (depths[0] > 0)
    assert both.mean() > 0.5
    assert np.median(np.abs(exact[both] - depths[0][both])) < 0.003


def test_the_object_from_recorded_files_is_within_the_goal(cup_set):
    from twin.depth_files import estimate_from_files

    est = estimate_from_files("cup", cup_set)
    task = load_task("cup")
    e_pos, e_ang = pose_errors(est.T_world_object, task.T_world_object_init,
                               object_symmetries(task))  # fmt: skip
    assert e_pos < 0.005 and e_ang < 3.0, (e_pos, e_ang)


def test_the_command_line_estimates_from_files(cup_set):
    r = subprocess.run([sys.executable, "-m", "twin.depth_files", "estimate", "cup", str(cup_set)],
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "deg from the task file's initial pose" in r.stdout


def test_a_plan_from_recorded_files(cup_set):
    from planner.api import PlanConfig, plan

    cfg = PlanConfig(seed=0, depth_files=str(cup_set), strategy="direct")
    assert cfg.perception == "cameras"
    res = plan("cup", cfg)
    assert res.ok, res.reason
    assert res.plan.scores["perception"]["pos_err_mm"] < 5.0


def _copy(src, dst):
    dst.mkdir()
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    return dst


@pytest.mark.parametrize(
    "spoil, says",
    [
        (lambda d: (d / INDEX).unlink(), "cameras.yaml: no such file"),
        (lambda d: (d / INDEX).write_text("cameras: [unclosed"), "not valid YAML"),
        (lambda d: (d / "front.png").unlink(), "front.png: no such file (camera 'front')"),
        (lambda d: Image.new("L", (848, 480)).save(d / "front.png"), "must be a 16-bit"),
        (lambda d: Image.new("I;16", (424, 240)).save(d / "front.png"),
         "424 x 240 px, camera 'front' is 848 x 480"),
        (lambda d: (d / "front.png").write_bytes(b"not a png"), "not a readable image"),
        (lambda d: _edit(d, lambda y: y.update(depth_scale=5)), "'depth_scale' must be"),
        (lambda d: _edit(d, lambda y: y["cameras"]["front"].pop("depth")),
         "camera 'front' needs a 'depth' image file"),
        (lambda d: _edit(d, lambda y: y["cameras"]["front"].update(fx=-1)), "front.fx"),
    ],
)  # fmt: skip
def test_bad_input_is_one_line_naming_the_file(cup_set, tmp_path, spoil, says):
    d = _copy(cup_set, tmp_path / "set")
    spoil(d)
    with pytest.raises(ValueError) as e:
        read_depth_set(d)
    assert says in str(e.value) and "\n" not in str(e.value)


def _edit(d, change):
    y = yaml.safe_load((d / INDEX).read_text())
    change(y)
    (d / INDEX).write_text(yaml.safe_dump(y))


def test_the_command_line_refuses_bad_input_with_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "twin.depth_files", "estimate", "cup",
                        str(tmp_path / "none")], capture_output=True, text=True,
                       timeout=300)  # fmt: skip
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "cameras.yaml: no such file" in r.stderr
