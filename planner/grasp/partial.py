"""Partial clouds: what one or two depth cameras see of an object standing on a table.

The grasp prior was trained on clouds sampled over the whole surface. A cell's cameras see
the faces turned towards them, never the face the object stands on, with depth noise that
grows with distance. `view_cloud` makes such clouds from dense surface samples, for the grasp
benchmark's partial-cloud rows (benchmarks.grasp `--clouds`):

- each camera looks at the object's centre from `distance` (0.85 m: the cell's cameras see
  the objects from 0.8-1.2 m, docs/perception.md §2), at an elevation drawn in [20, 60] deg
  above the table (the object frame's x-y plane) and an azimuth drawn at random; a second
  camera stands opposite (azimuth + 180 +- 30 deg), as the cell's `front` and `back` do;
- visibility by a z-buffer at the D435's focal length (446.8 px at 848 px and 87 deg):
  a sample is seen where its normal faces the camera and it lies within 1.5 mm of the
  nearest sample in its pixel;
- the depth along each ray spoilt by the D435's axial noise (sigma_z = z^2 s / (f B), s =
  0.08 px, B = 50 mm: 1.3 mm at 0.85 m; twin.camera_section.NOISE_DEFAULTS);
- nothing below z = `floor_m` in the object frame is seen (it stands on the table there).

The object frame's z axis is taken as up: a task's object frame need not be, so callers
with a task object pass the clouds the cameras actually saw instead (benchmarks.grasp does,
through twin.perceive_cameras).
"""

from __future__ import annotations

import numpy as np

FOCAL_PX = 446.8  #: the D435's focal length at 848 x 480 and 87 deg horizontal FOV
SUBPIXEL_PX = 0.08
BASELINE_M = 0.05
DISTANCE_M = 0.85
ZBUF_TOL_M = 0.0015  #: a sample within this of its pixel's nearest one is seen


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """R_world_camera, OpenCV convention (z forward, x right, y down), x horizontal."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def view_directions(n_views: int, rng: np.random.Generator) -> np.ndarray:
    """(n_views, 3) unit vectors from the object towards each camera."""
    az0 = rng.uniform(0, 2 * np.pi)
    out = []
    for i in range(n_views):
        az = az0 + (np.pi + rng.uniform(-np.pi / 6, np.pi / 6)) * i
        el = np.radians(rng.uniform(20.0, 60.0))
        out.append([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return np.array(out)


def visible(points: np.ndarray, normals: np.ndarray, eye: np.ndarray, target: np.ndarray):
    """(mask (N,), depth (N,) [m]) of the samples seen from `eye` looking at `target`."""
    R = _look_at(eye, target)
    pc = (points - eye) @ R  # camera frame
    z = pc[:, 2]
    facing = np.einsum("ij,ij->i", normals, eye - points) > 0
    ok = facing & (z > 0.05)
    u = np.floor(FOCAL_PX * pc[:, 0] / np.maximum(z, 1e-6)).astype(np.int64)
    v = np.floor(FOCAL_PX * pc[:, 1] / np.maximum(z, 1e-6)).astype(np.int64)
    pix = (u - u[ok].min(initial=0)) * 1_000_003 + (v - v[ok].min(initial=0))
    idx = np.flatnonzero(ok)
    order = idx[np.lexsort((z[idx], pix[idx]))]  # by pixel, nearest first
    first = np.ones(len(order), bool)
    first[1:] = pix[order][1:] != pix[order][:-1]
    near = np.maximum.accumulate(np.where(first, np.arange(len(order)), 0))
    seen = z[order] <= z[order][near] + ZBUF_TOL_M
    mask = np.zeros(len(points), bool)
    mask[order[seen]] = True
    return mask, z


def view_cloud(
    points: np.ndarray,
    normals: np.ndarray,
    n_views: int,
    rng: np.random.Generator,
    distance: float = DISTANCE_M,
    noise: bool = True,
    floor_m: float | None = None,
) -> np.ndarray:
    """The part of a dense surface sample (points, outward normals (N, 3), object frame) that
    `n_views` cameras see, with axial noise: (M, 3) [m], object frame. floor_m: the height
    of the table in the object frame (default: the lowest sample + 2 mm)."""
    points, normals = np.asarray(points, float), np.asarray(normals, float)
    centre = 0.5 * (points.min(0) + points.max(0))
    floor = points[:, 2].min() + 0.002 if floor_m is None else floor_m
    above = points[:, 2] > floor
    out = []
    for d in view_directions(n_views, rng):
        eye = centre + distance * d
        mask, z = visible(points, normals, eye, centre)
        mask &= above
        p = points[mask]
        if noise:
            ray = (p - eye) / np.linalg.norm(p - eye, axis=1, keepdims=True)
            sigma = z[mask] ** 2 * SUBPIXEL_PX / (FOCAL_PX * BASELINE_M)
            p = p + ray * (sigma * rng.standard_normal(len(p)))[:, None]
        out.append(p)
    return np.concatenate(out).astype(np.float32)
