"""Camera extrinsics on the twin (calibration.camera): the twin renders the front camera at its
TRUE pose (2 cm and 2 deg from the configured one); the solver is given the configured cell
and the images only, and must recover the true pose. Refusals: the target hidden, too few
poses, coplanar poses. The CLI end to end, and the cell config it writes.

Measured (seeds 0-2, front and back, 10 poses): 0.16-0.33 mm and 0.010-0.021 deg from the
true pose, RMS residual 0.15-0.20 mm; the tolerances below (1 mm, 0.1 deg) leave a 3x margin
and still fail a solution that stays at the configured pose (20 mm, 2 deg)."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from calibration.camera import (
    MIN_DETECTIONS,
    CameraCalibrationError,
    TwinCamera,
    calibrate_camera,
    camera_of,
    plan_poses,
)
from calibration.cellfile import write_camera
from calibration.rigid import rot_deg
from tests.calibration.cal_helpers import REPO, run_cli
from twin.cell import load_cell
from twin.poses import axis_angle_to_mat, mat_to_quat

CAMERA, ARM = "front", "left"
TOL_MM, TOL_DEG = 1.0, 0.1
OFF_M, OFF_DEG = 0.020, 2.0  #: the true pose's offset from the configured one


def _errors(T, T_ref) -> tuple[float, float]:
    return float(np.linalg.norm(T[:3, 3] - T_ref[:3, 3]) * 1000), rot_deg(
        T[:3, :3] @ T_ref[:3, :3].T
    )


@pytest.fixture(scope="module")
def cells(tmp_path_factory):
    """(nominal cell, true cell): the true one has the front camera 2 cm and 2 deg off."""
    d = tmp_path_factory.mktemp("camcells")
    nominal_path = d / "cell.yaml"
    nominal_path.write_text((REPO / "mjcf/cell/cell.yaml").read_text())
    nominal = load_cell(nominal_path)
    cam = camera_of(nominal, CAMERA)
    raw = yaml.safe_load(nominal_path.read_text())
    dpos = np.array([0.012, -0.010, 0.013])
    dpos *= OFF_M / np.linalg.norm(dpos)
    R = axis_angle_to_mat([0.3, 1.0, -0.5], np.radians(OFF_DEG)) @ cam.T_world_cam[:3, :3]
    block = raw["cameras"][CAMERA]
    del block["look_at"]
    block["pos"] = (cam.T_world_cam[:3, 3] + dpos).tolist()
    block["quat"] = mat_to_quat(R).tolist()
    true_path = d / "true.yaml"
    true_path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return nominal, load_cell(true_path)


@pytest.fixture(scope="module")
def poses(cells):
    return plan_poses(cells[0], CAMERA, ARM)


def test_poses_span_a_volume_in_view(cells, poses):
    from calibration.camera import target_scene
    from calibration.register import spread

    nominal, _ = cells
    assert len(poses) >= MIN_DETECTIONS
    ts = target_scene(nominal, ARM)
    P = np.array([ts.set_pose(q) for q in poses])
    s = spread(P)
    assert s[1] > 0.08 and s[2] > 0.04, s  # a volume, not a plane


def test_recovers_the_true_pose(cells, poses):
    nominal, true = cells
    T_true = camera_of(true, CAMERA).T_world_cam
    T_conf = camera_of(nominal, CAMERA).T_world_cam
    e0 = _errors(T_conf, T_true)
    assert e0[0] > 19 and e0[1] > 1.9  # the configured pose really is off
    obs = TwinCamera(true, CAMERA, ARM, seed=0)
    try:
        # the solver gets the configured cell and the images, never the true cell
        res = calibrate_camera(nominal, CAMERA, ARM, obs, poses, seed=0)
    finally:
        obs.close()
    e_mm, e_deg = _errors(res.T_world_cam, T_true)
    assert e_mm <= TOL_MM and e_deg <= TOL_DEG, (e_mm, e_deg)
    assert res.reg.rms < 0.0008 and res.reg.inliers.all()
    assert res.reg.t_std.max() < 0.0005 and res.reg.rot_std_deg.max() < 0.05
    assert all(d.pixels >= 500 for d in res.detections)
    dpos, drot = res.correction
    assert abs(dpos - OFF_M) < 0.002 and abs(drot - OFF_DEG) < 0.1


def test_refuses_a_hidden_target(cells, poses):
    nominal, true = cells
    obs = TwinCamera(true, CAMERA, ARM, seed=0, hide_target=True)
    try:
        with pytest.raises(CameraCalibrationError, match=r"^camera front: the target is not "
                           r"seen at pose 1 \("):  # fmt: skip
            calibrate_camera(nominal, CAMERA, ARM, obs, poses, bootstrap=0)
    finally:
        obs.close()


def test_refuses_too_few_poses(cells, poses):
    nominal, _ = cells
    with pytest.raises(CameraCalibrationError, match=r"^camera front: 5 target poses, need at "
                       r"least 8"):  # fmt: skip
        calibrate_camera(nominal, CAMERA, ARM, lambda q: None, poses[:5])


def test_refuses_coplanar_poses(cells):
    nominal, true = cells
    flat = plan_poses(nominal, CAMERA, ARM, n=8, depths=(0.55,))  # one depth: one plane
    assert len(flat) == 8
    obs = TwinCamera(true, CAMERA, ARM, seed=1)
    try:
        with pytest.raises(CameraCalibrationError, match=r"^camera front: the points are near "
                           r"coplanar"):  # fmt: skip
            calibrate_camera(nominal, CAMERA, ARM, obs, flat, bootstrap=0)
    finally:
        obs.close()


def test_write_camera_without_a_cameras_section(tmp_path):
    text = (REPO / "mjcf/cell/cell.yaml").read_text()
    src = tmp_path / "cell.yaml"
    src.write_text(text[: text.index("cameras:")])  # the default cameras
    T = camera_of(load_cell(src), "back").T_world_cam.copy()
    T[:3, 3] += [0.01, 0.0, -0.02]
    out = tmp_path / "out.yaml"
    assert write_camera(src, "back", T, "test", out) is None  # a new file: no backup
    cell = load_cell(out)
    assert np.allclose(camera_of(cell, "back").T_world_cam, T, atol=1e-8)
    assert np.allclose(camera_of(cell, "front").T_world_cam, camera_of(load_cell(src),
                       "front").T_world_cam)  # fmt: skip
    assert src.read_text() == text[: text.index("cameras:")]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cell.yaml", "out.yaml"]


def test_cli_writes_the_calibrated_pose(cells, tmp_path):
    nominal, true = cells
    out = tmp_path / "calibrated.yaml"
    r = run_cli("camera", CAMERA, "--arm", ARM, "--cell", nominal.path, "--twin-cell",
                true.path, "--out", out, "--seed", 2, "--poses", 9)  # fmt: skip
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert sum(1 for ln in lines if ln.strip()[:1].isdigit() and "(" in ln) == 9
    assert any(ln.startswith("  vs configured: ") for ln in lines)
    T = camera_of(load_cell(out), CAMERA).T_world_cam
    e_mm, e_deg = _errors(T, camera_of(true, CAMERA).T_world_cam)
    assert e_mm <= TOL_MM and e_deg <= TOL_DEG, (e_mm, e_deg)
    text = out.read_text()
    assert "# calibrated by python -m calibration camera front" in text
    assert "# [m] table top centre" in text  # the rest of the file kept, comments too
    assert Path(nominal.path).read_text() == (REPO / "mjcf/cell/cell.yaml").read_text()


@pytest.mark.parametrize(
    "args, msg",
    [
        (["camera", "side"], "no camera 'side' in"),
        (["camera", "front", "--cell", "/nonexistent/cell.yaml"], "file not found"),
        (["camera", "front", "--poses", "3"], "3 target poses, need at least 8"),
        (["camera", "front", "--out", "/nonexistent/dir/x.yaml"], "no such folder"),
    ],
)
def test_cli_bad_input(args, msg):
    r = run_cli(*args, timeout=120)
    assert r.returncode == 2, (r.stdout, r.stderr)
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and msg in err[0], r.stderr
    assert "Traceback" not in r.stderr
