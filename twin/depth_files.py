"""Depth images from files: the perception's input from real cameras.

A depth set is a folder with `cameras.yaml` and one 16-bit PNG per camera:

```yaml
depth_scale: 0.001          # [m] per PNG unit (RealSense's default depth unit: 1 mm)
cameras:
  front:                    # the cell config's camera fields (docs/perception.md) ...
    pos: [0.0, 1.15, 0.5]
    quat: [w, x, y, z]      # the optical frame (x right, y down, z forward) in the world
    width: 848
    height: 480
    fx: 421.4
    fy: 421.4
    depth: front.png        # ... and the image, relative to the folder; 0: no depth
```

`read_depth_set` checks all of it and says what is wrong with which file in one line;
`estimate_from_files` segments the images against the known cell rendered from the same
cameras, fuses them and registers the object's mesh (twin.perceive_cameras), as for the
simulated cameras. `write_depth_set` writes a set (`python -m twin.depth_files record`
renders the twin's cameras, with their noise model, into one: a recorded set to test with).

    python -m twin.depth_files record cup runs/depth_cup      # the twin's cameras -> files
    python -m twin.depth_files estimate cup runs/depth_cup    # files -> the object's pose
"""

from __future__ import annotations

import argparse
import io
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from twin.camera_section import CameraConfig, parse_camera
from twin.poses import mat_to_quat

INDEX = "cameras.yaml"
DEPTH_SCALE = 0.001  #: [m] per unit: RealSense's default depth unit


def to_units(z, scale: float = DEPTH_SCALE) -> np.ndarray:
    """A depth image [m] -> uint16 depth units of `scale` [m] (rounded; NaN and beyond the
    16 bits: 0, no depth)."""
    units = np.round(np.nan_to_num(np.asarray(z, float), nan=0.0) / scale)
    units[(units < 0) | (units > 65535)] = 0
    return units.astype(np.uint16)


def to_metres(units, scale: float, cam: CameraConfig) -> np.ndarray:
    """Depth units -> a depth image [m], float32, 0 outside the camera's range."""
    z = np.asarray(units).astype(np.float32) * np.float32(scale)
    z[(z < cam.min_depth_m) | (z > cam.max_depth_m)] = 0.0
    return z


def write_depth_set(folder, cameras, depths, scale: float = DEPTH_SCALE) -> Path:
    """cameras (CameraConfig) and their depth images [m] -> folder/cameras.yaml and one
    16-bit PNG each (rounded to `scale`; beyond the 16 bits: 0, no depth). Each file is
    written to a temporary name and renamed; the index last."""
    from PIL import Image

    from twin.files import atomic_write

    folder = Path(folder)
    index = {"depth_scale": float(scale), "cameras": {}}
    for cam, z in zip(cameras, depths, strict=True):
        buf = io.BytesIO()
        Image.fromarray(to_units(z, scale)).save(buf, format="PNG")
        atomic_write(folder / f"{cam.name}.png", buf.getvalue())
        T = cam.T_world_cam
        index["cameras"][cam.name] = {
            "pos": [float(v) for v in T[:3, 3]],
            "quat": [float(v) for v in mat_to_quat(T[:3, :3])],
            "width": cam.width, "height": cam.height,
            "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
            "min_depth_m": cam.min_depth_m, "max_depth_m": cam.max_depth_m,
            "depth": f"{cam.name}.png",
        }  # fmt: skip
    atomic_write(folder / INDEX, yaml.safe_dump(index, sort_keys=False))
    return folder


def read_depth_set(folder) -> tuple[tuple[CameraConfig, ...], list[np.ndarray]]:
    """folder -> (cameras, depth images [m], float32, 0 where there is none); ValueError
    with one line naming the file and what is wrong."""
    cameras, units, scale = read_depth_units(folder)
    return cameras, [to_metres(u, scale, c) for c, u in zip(cameras, units, strict=True)]


def read_depth_units(folder) -> tuple[tuple[CameraConfig, ...], list[np.ndarray], float]:
    """folder -> (cameras, the images as stored: uint16 depth units, the depth scale [m]
    per unit); checked as read_depth_set says."""
    from PIL import Image, UnidentifiedImageError

    folder = Path(folder)
    path = folder / INDEX
    if not path.is_file():
        raise ValueError(f"{path}: no such file (a depth set needs {INDEX} and its images)")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" (line {mark.line + 1})" if mark is not None else ""
        raise ValueError(f"{path}: not valid YAML{at}") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("cameras"), dict) or not raw["cameras"]:
        raise ValueError(f"{path}: needs a non-empty 'cameras' mapping")
    unknown = set(raw) - {"cameras", "depth_scale"}
    if unknown:
        raise ValueError(f"{path}: unknown field '{sorted(unknown)[0]}' (valid: cameras, "
                         "depth_scale)")  # fmt: skip
    scale = raw.get("depth_scale", DEPTH_SCALE)
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not 0 < scale < 1:
        raise ValueError(f"{path}: field 'depth_scale' must be a number in (0, 1) m, got "
                         f"{scale!r}")  # fmt: skip
    cameras, units = [], []
    for name, entry in raw["cameras"].items():
        if not isinstance(entry, dict) or "depth" not in entry:
            raise ValueError(f"{path}: camera '{name}' needs a 'depth' image file")
        # `noise` (default d435) describes the camera's depth noise: the segmentation's
        # thresholds scale with it; nothing is added to real images
        fields = {k: v for k, v in entry.items() if k != "depth"}
        try:
            cam = parse_camera(str(name), fields)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None
        img = folder / str(entry["depth"])
        if not img.is_file():
            raise ValueError(f"{img}: no such file (camera '{name}')")
        try:
            with Image.open(img) as im:
                a = np.asarray(im)
                mode = im.mode
        except (UnidentifiedImageError, OSError):
            raise ValueError(f"{img}: not a readable image (camera '{name}')") from None
        if a.ndim != 2 or a.dtype not in (np.uint16, np.int32) or mode not in ("I;16", "I"):
            raise ValueError(f"{img}: must be a 16-bit single-channel PNG (depth units), got "
                             f"mode {mode} (camera '{name}')")  # fmt: skip
        if a.shape != (cam.height, cam.width):
            raise ValueError(f"{img}: {a.shape[1]} x {a.shape[0]} px, camera '{name}' is "
                             f"{cam.width} x {cam.height}")  # fmt: skip
        cameras.append(cam)
        units.append(a if a.dtype == np.uint16 else to_units(a, 1.0))
    return tuple(cameras), units, float(scale)


def estimate_from_files(task, folder, cell=None, seed: int = 0):
    """The object's pose from a depth set (twin.perceive_cameras.PoseEstimate): the task's
    cell with the set's cameras, the expected depth of the known cell rendered from them."""
    cameras, depths = read_depth_set(folder)
    return estimate_from_depths(task, cameras, depths, cell, seed)


def estimate_from_depths(task, cameras, depths, cell=None, seed: int = 0):
    """The object's pose from cameras (CameraConfig) and their depth images [m] as
    read_depth_set returns them (from files or from Zenoh, twin.depth_stream)."""
    from twin.cell import load_cell
    from twin.perceive_cameras import estimate_object_pose
    from twin.scene import build_scene

    cell = cell or load_cell()
    scene = build_scene(task, replace(cell, cameras=tuple(cameras)))
    return estimate_object_pose(scene, seed=seed, depths=list(depths))


def render_depths(task, seed: int = 0, cell=None):
    """(cameras, depth images [m]): the twin's cameras (with their noise model, at `seed`)
    looking at `task`'s initial state."""
    from twin.cameras import CameraRig
    from twin.perceive_cameras import _home_data
    from twin.scene import build_scene

    scene = build_scene(task, cell)
    with CameraRig(scene) as rig:
        return rig.cameras, rig.depth_images(_home_data(scene), seed)


def record(task, folder, seed: int = 0, cell=None) -> Path:
    """The twin's cameras (with their noise model, at `seed`) looking at `task`'s initial
    state -> a depth set in folder."""
    return write_depth_set(folder, *render_depths(task, seed, cell))


def report_estimate(task, est) -> str:
    """The estimate's lines for the command lines: the pose, its fit and its distance from
    the task file's initial pose."""
    from twin.perceive_cameras import object_symmetries, pose_errors
    from twin.task import load_task

    T = est.T_world_object
    task = load_task(task)
    e_pos, e_ang = pose_errors(T, task.T_world_object_init, object_symmetries(task))
    return (
        f"object at ({T[0, 3]:.4f}, {T[1, 3]:.4f}, {T[2, 3]:.4f}) m, fitness {est.fitness:.2f}, "
        f"rmse {1000 * est.rmse_m:.1f} mm, {len(est.clouds['object'])} points\n"
        f"{1000 * e_pos:.1f} mm and {e_ang:.1f} deg from the task file's initial pose"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m twin.depth_files",
                                 description=__doc__.split("\n")[0])  # fmt: skip
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="render the twin's cameras into a depth set")
    e = sub.add_parser("estimate", help="the object's pose from a depth set")
    for p in (r, e):
        p.add_argument("task", help="a built-in task name or a task file")
        p.add_argument("folder", help="the depth set's folder")
        p.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    from twin.cell import CellConfigError
    from twin.task import TaskError

    try:
        if args.cmd == "record":
            print(f"wrote {record(args.task, args.folder, args.seed)}")
            return 0
        est = estimate_from_files(args.task, args.folder, seed=args.seed)
    except (ValueError, TaskError, CellConfigError, RuntimeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(report_estimate(args.task, est))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
