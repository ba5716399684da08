"""`python -m calibration camera NAME --arm ARM`: a depth camera's pose from the target ball
(calibration.camera), on the twin; --out writes the cell config with the camera's pose."""

from __future__ import annotations

from pathlib import Path

from calibration.cli import EXIT_INPUT, EXIT_OK, cell_arg, error


def cmd_camera(args) -> int:
    import numpy as np

    from calibration.camera import (
        MAX_RMS_M,
        N_POSES,
        CameraCalibrationError,
        Target,
        TwinCamera,
        calibrate_camera,
        camera_of,
        plan_poses,
    )
    from calibration.cellfile import CellWriteError, write_camera
    from calibration.rigid import quat_wxyz, rot_deg
    from twin.cell import CellConfigError

    obs = None
    n_poses = N_POSES if args.poses is None else args.poses
    max_rms = MAX_RMS_M if args.max_rms_mm is None else args.max_rms_mm / 1000
    try:
        if n_poses < 1:
            raise CameraCalibrationError(f"camera {args.name}: --poses must be >= 1")
        cell = cell_arg(args.cell)
        twin = cell_arg(args.twin_cell) if args.twin_cell else cell
        cam = camera_of(cell, args.name)
        camera_of(twin, args.name)
        if args.out and not Path(args.out).parent.is_dir():
            raise CellWriteError(f"{Path(args.out).parent}: no such folder")
        target = Target()
        poses = plan_poses(cell, args.name, args.arm, n=n_poses, target=target)
        print(
            f"camera {args.name}: {len(poses)} poses of the {args.arm} arm, target "
            f"{target.radius * 1000:.0f} mm sphere at {list(target.offset)} m (flange); the "
            f"twin's camera from {twin.path}",
            flush=True,
        )
        obs = TwinCamera(twin, args.name, args.arm, target, seed=args.seed)
        res = calibrate_camera(
            cell, args.name, args.arm, obs, poses, target, seed=args.seed,
            bootstrap=args.bootstrap, max_rms_m=max_rms,
            log=lambda m: print(f"  {m}", flush=True),
        )  # fmt: skip
        backup = None
        if args.out:
            note = f"calibrated by python -m calibration camera {args.name} --arm {args.arm}"
            backup = write_camera(cell.path, args.name, res.T_world_cam, note, Path(args.out))
    except (CameraCalibrationError, CellConfigError, CellWriteError) as e:
        return error(f"{e}; no cell config written", EXIT_INPUT)
    finally:
        if obs is not None:
            obs.close()
    r = res.reg
    print(" pose  centre in the camera frame [m]       pixels  residual [mm]")
    for i, (d, e, ok) in enumerate(zip(res.detections, r.residuals, r.inliers, strict=True)):
        c = ", ".join(f"{x:+.4f}" for x in d.centre)
        flag = "" if ok else "  outlier"
        print(f" {i + 1:4d}  ({c})  {d.pixels:6d}  {e * 1000:8.2f}{flag}")
    T = res.T_world_cam
    dpos, drot = res.correction
    dp = (T[:3, 3] - cam.T_world_cam[:3, 3]) * 1000
    print(f"camera {args.name}: pos {np.round(T[:3, 3], 5).tolist()} m, quat (wxyz) "
          f"{np.round(quat_wxyz(T[:3, :3]), 6).tolist()}")  # fmt: skip
    print(f"  vs configured: {dpos * 1000:.2f} mm ({', '.join(f'{x:+.2f}' for x in dp)}), "
          f"{drot:.3f} deg")  # fmt: skip
    print(f"  RMS {r.rms * 1000:.2f} mm over {int(r.inliers.sum())}/{len(r.inliers)} poses; "
          f"std {np.round(r.t_std * 1000, 2).tolist()} mm, "
          f"{np.round(r.rot_std_deg, 3).tolist()} deg (bootstrap)")  # fmt: skip
    if args.twin_cell:
        Tt = camera_of(twin, args.name).T_world_cam
        print(f"  vs the twin's true pose: {np.linalg.norm(T[:3, 3] - Tt[:3, 3]) * 1000:.2f} mm, "
              f"{rot_deg(T[:3, :3] @ Tt[:3, :3].T):.3f} deg")  # fmt: skip
    for n in r.notes:
        print(f"  {n}")
    if args.out:
        kept = f" (previous: {backup.name})" if backup else ""
        print(f"  cell config written to {args.out}{kept}")
    return EXIT_OK


def add_camera_parser(sub) -> None:
    c = sub.add_parser("camera", help="a depth camera's pose from a ball the arm holds (twin)")
    c.add_argument("name", help="the camera (cell config's cameras: section)")
    c.add_argument("--arm", choices=("left", "right"), default="left", help="arm with the ball")
    c.add_argument("--seed", type=int, default=0, help="depth noise and RANSAC seed")
    c.add_argument("--cell", help="cell config (default $BICELL_CELL or mjcf/cell)")
    c.add_argument("--twin-cell", help="the twin's cell config: where the camera really is "
                   "(default: --cell)")  # fmt: skip
    c.add_argument("--out", help="write the cell config with the camera's new pose here")
    c.add_argument("--poses", type=int, help="target poses (default calibration.camera.N_POSES)")
    c.add_argument("--bootstrap", type=int, default=400, help="bootstrap resamples")
    c.add_argument("--max-rms-mm", type=float, help="refuse above this RMS residual [mm] "
                   "(default calibration.camera.MAX_RMS_M)")  # fmt: skip
    c.set_defaults(fn=cmd_camera)
