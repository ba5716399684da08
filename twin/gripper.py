"""Gripper geometry read from mjcf/gripper/gripper.xml, the one place it is defined.

Everything the planner needs about the gripper (stroke, TCP offset, pad size, collision
spheres) is derived here from the compiled model, so nothing is typed twice.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np

from link.resources import GRIPPER_XML

FINGERS = ("finger_left", "finger_right")


@dataclass(frozen=True)
class GripperGeometry:
    """Gripper dimensions in the grasp frame (x closing, z approach), all in metres."""

    stroke: float  #: [m] maximum opening between the pads
    tcp_z: float  #: [m] TCP offset along +z from the grasp frame origin
    pad_half_size: np.ndarray  #: (3,) [m] pad box half extents (x thickness, y width, z height)
    pad_center_z: float  #: [m] pad centre along z
    max_force: float  #: [N] actuator force limit
    #: collision boxes: name -> (centre (3,), half size (3,), moves_with) where moves_with is
    #: -1 (left finger, shifts by -width/2 in x), +1 (right finger), 0 (palm)
    boxes: tuple

    def collision_spheres(
        self,
        width: float,
        spacing: float = 0.02,
        finger_spacing: float | None = None,
        exclude: tuple[str, ...] = (),
    ) -> np.ndarray:
        """Spheres (K, 4) = [x, y, z, r] in the grasp frame covering the collision geoms.

        width: [m] opening between the pads; spacing: [m] sphere grid on the palm;
        finger_spacing: [m] finer grid on fingers and pads (default: spacing), so the spheres
        hug the fingertips that must come close to tables and bin floors; exclude: boxes whose
        name contains one of these strings are left out (e.g. "pad").
        """
        out = []
        for name, c, h, side in self.boxes:
            if any(x in name for x in exclude):
                continue
            c = np.array(c, dtype=float)
            c[0] += side * width / 2.0
            sp = spacing if side == 0 or finger_spacing is None else finger_spacing
            out.append(_cover_box(c, np.asarray(h), sp))
        return np.concatenate(out, axis=0)


def _cover_box(center: np.ndarray, half: np.ndarray, spacing: float) -> np.ndarray:
    """Spheres whose union contains an axis-aligned box (centre, half extents)."""
    n = np.maximum(1, np.ceil(2 * half / spacing)).astype(int)
    cell_half = half / n
    axes = [center[i] - half[i] + cell_half[i] * (2 * np.arange(n[i]) + 1) for i in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    r = float(np.linalg.norm(cell_half))  # circumscribes each cell
    return np.concatenate([g, np.full((len(g), 1), r)], axis=1)


@lru_cache(maxsize=4)
def gripper_geometry(xml: str | Path = GRIPPER_XML) -> GripperGeometry:
    """Read the gripper model and derive its geometry (cached)."""
    m = mujoco.MjModel.from_xml_path(str(xml))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)  # fingers at q = 0: closed, pads touching at x = 0
    tcp = d.site("tcp").xpos.copy()
    jr = m.joint("finger_right_joint").range
    stroke = float(2 * jr[1])
    boxes = []
    pad = m.geom("pad_right")
    for gid in range(m.ngeom):
        if m.geom_group[gid] != 3:
            continue
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, gid)
        body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[gid])
        side = {"finger_left": -1, "finger_right": 1}.get(body, 0)
        size = m.geom_size[gid].copy()
        if m.geom_type[gid] == mujoco.mjtGeom.mjGEOM_CYLINDER:
            size = np.array([size[0], size[0], size[1]])  # its bounding box
        elif m.geom_type[gid] != mujoco.mjtGeom.mjGEOM_BOX:
            raise ValueError(f"{xml}: collision geom '{name}' must be a box or cylinder")
        boxes.append((name, tuple(d.geom_xpos[gid]), tuple(size), side))
    act = m.actuator("fingers")
    return GripperGeometry(
        stroke=stroke,
        tcp_z=float(tcp[2]),
        pad_half_size=pad.size.copy(),
        pad_center_z=float(d.geom("pad_right").xpos[2]),
        max_force=float(act.forcerange[1]),
        boxes=tuple(boxes),
    )
