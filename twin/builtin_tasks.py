"""Generator of the three built-in task files in mjcf/tasks/ (run: python -m twin.builtin_tasks).

Each object is made of convex primitives so collisions are exact; its body frame is placed
at its centre of mass (a rotated grasped object drifts otherwise, docs/libraries.md 5).
The geometry is described in a "design frame" (resting pose, base on z = 0), the centre of
mass found by compiling once, and the geoms written relative to it.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

from link.resources import TASK_DIR
from twin.poses import axis_angle_to_quat, quat_mul, quat_to_mat

OBJ_RGBA = {
    "cup": "0.85 0.25 0.2 1",
    "t_brick": "0.95 0.65 0.1 1",
    "bridge_brick": "0.2 0.55 0.9 1",
}


def _fmt(v) -> str:
    return " ".join(f"{(0.0 if abs(x) < 1e-12 else x) + 0.0:.6g}" for x in v)


def cup_parts():
    """Hollow cup: 12 wall staves, a bottom disc and a 3-part handle (design frame: upright)."""
    r_out, wall, h, bottom = 0.045, 0.006, 0.10, 0.008
    r_mid = r_out - wall / 2
    half_w = r_mid * math.tan(math.pi / 12) + 0.0008
    parts = []
    for k in range(12):
        ang = 2 * math.pi * k / 12
        c = (r_mid * math.cos(ang), r_mid * math.sin(ang), h / 2)
        q = axis_angle_to_quat((0, 0, 1), ang)
        parts.append(("box", c, q, (wall / 2, half_w, h / 2)))
    parts.append(("cylinder", (0, 0, bottom / 2), (1, 0, 0, 0), (r_out - 0.001, bottom / 2)))
    # handle on +x: two arms and a grip bar
    parts.append(("box", (r_out + 0.014, 0, 0.078), (1, 0, 0, 0), (0.016, 0.006, 0.005)))
    parts.append(("box", (r_out + 0.014, 0, 0.026), (1, 0, 0, 0), (0.016, 0.006, 0.005)))
    parts.append(("box", (r_out + 0.027, 0, 0.052), (1, 0, 0, 0), (0.005, 0.006, 0.031)))
    return parts, 1100.0


def t_brick_parts():
    """T-shaped brick lying flat (design frame): bar along x at +y, stem toward -y."""
    parts = [
        ("box", (0, 0.05, 0.02), (1, 0, 0, 0), (0.06, 0.02, 0.02)),
        ("box", (0, -0.01, 0.02), (1, 0, 0, 0), (0.02, 0.04, 0.02)),
    ]
    return parts, 700.0


def bridge_parts():
    """Bridge-shaped brick standing upright (design frame): a slab on two legs."""
    parts = [
        ("box", (0, 0, 0.05), (1, 0, 0, 0), (0.065, 0.025, 0.015)),
        ("box", (-0.045, 0, 0.0175), (1, 0, 0, 0), (0.02, 0.025, 0.0175)),
        ("box", (0.045, 0, 0.0175), (1, 0, 0, 0), (0.02, 0.025, 0.0175)),
    ]
    return parts, 600.0


def _geoms_xml(parts, offset, indent: str, visual_only: bool, rgba: str) -> str:
    lines = []
    for i, (kind, c, q, size) in enumerate(parts):
        p = np.asarray(c) - offset
        if visual_only:
            attrs = f'contype="0" conaffinity="0" group="2" rgba="{rgba[:-1]}0.35"'
        else:
            attrs = f'name="part{i}" class="object" rgba="{rgba}"'
        lines.append(
            f'{indent}<geom type="{kind}" pos="{_fmt(p)}" quat="{_fmt(q)}" size="{_fmt(size)}" '
            f"{attrs}/>"
        )
    return "\n".join(lines)


def _com(parts, density: float) -> np.ndarray:
    xml = "<mujoco><worldbody><body name='o'><freejoint/>"
    for kind, c, q, size in parts:
        xml += f"<geom type='{kind}' pos='{_fmt(c)}' quat='{_fmt(q)}' size='{_fmt(size)}' "
        xml += f"density='{density}'/>"
    xml += "</body></worldbody></mujoco>"
    m = mujoco.MjModel.from_xml_string(xml)
    return m.body_ipos[1].copy()


def _world_pose(origin, quat, com):
    """Body pose (pos, quat) whose design frame sits at `origin` with `quat`."""
    return np.asarray(origin) + quat_to_mat(quat) @ com, np.asarray(quat)


def _settle(xml: str, seconds: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Drop the object onto the table (and fixtures) and return its resting pose."""
    spec = mujoco.MjSpec.from_string(xml)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1])
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 100
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, int(seconds / m.opt.timestep))
    b = m.body("object").id
    if np.linalg.norm(d.cvel[b]) > 1e-3:
        raise RuntimeError("object did not come to rest")
    return d.xpos[b].copy(), d.xquat[b].copy()


def write_task(name: str, difficulty: str, parts, density, init, target, fixtures: str) -> Path:
    com = _com(parts, density)
    p0, q0 = _world_pose(*init, com)
    p1, q1 = _world_pose(*target, com)
    xml = _task_xml(name, difficulty, parts, density, com, (p0, q0), (p1, q1), fixtures)
    p0, q0 = _settle(xml)
    xml = _task_xml(name, difficulty, parts, density, com, (p0, q0), (p1, q1), fixtures)
    path = TASK_DIR / f"{name}.xml"
    TASK_DIR.mkdir(parents=True, exist_ok=True)
    path.write_text(xml)
    return path


def _task_xml(name, difficulty, parts, density, com, init, target, fixtures) -> str:
    (p0, q0), (p1, q1) = init, target
    rgba = OBJ_RGBA[name]
    return f"""<!-- Built-in task '{name}', generated by `python -m twin.builtin_tasks`.
     The object's body frame is its centre of mass; target = pose to reach. -->
<mujoco model="{name}">
  <custom>
    <text name="difficulty" data="{difficulty}"/>
  </custom>
  <default>
    <default class="object">
      <geom density="{density}" friction="1 0.005 0.0001" condim="4" solref="0.004 1"
            solimp="0.95 0.99 0.001 0.5 2"/>
    </default>
    <default class="fixture">
      <geom rgba="0.62 0.6 0.58 1" friction="0.9 0.005 0.0001"/>
    </default>
  </default>
  <worldbody>
{fixtures}
    <body name="object" pos="{_fmt(p0)}" quat="{_fmt(q0)}">
      <freejoint/>
{_geoms_xml(parts, com, "      ", False, rgba)}
    </body>
    <body name="target" mocap="true" pos="{_fmt(p1)}" quat="{_fmt(q1)}">
{_geoms_xml(parts, com, "      ", True, rgba)}
    </body>
  </worldbody>
</mujoco>
"""


def _box(name, pos, size, cls="fixture"):
    return (
        f'    <geom name="{name}" class="{cls}" type="box" pos="{_fmt(pos)}" size="{_fmt(size)}"/>'
    )


def main() -> None:
    # cup: lying on its side (axis along +y, a stave down), placed upright on the right
    q_side = axis_angle_to_quat((1, 0, 0), math.radians(-90.0))
    write_task(
        "cup",
        "easy",
        *cup_parts(),
        init=((-0.3, 0.6, 0.045 - 0.0), q_side),
        target=((0.3, 0.6, 0.0005), axis_angle_to_quat((0, 0, 1), math.radians(60.0))),
        fixtures="",
    )
    # t_brick: flat on the table, placed standing (bar down, stem up) on a shelf block
    shelf = _box("shelf", (0.35, 0.65, 0.06), (0.12, 0.10, 0.06))
    write_task(
        "t_brick",
        "medium",
        *t_brick_parts(),
        init=((-0.3, 0.55, 0.0005), (1, 0, 0, 0)),
        target=(
            (0.35, 0.65 + 0.02, 0.12 + 0.0705),
            quat_mul(
                axis_angle_to_quat((0, 0, 1), math.radians(25.0)),
                axis_angle_to_quat((1, 0, 0), math.radians(-90.0)),
            ),
        ),
        fixtures=shelf,
    )
    # bridge_brick: lying on its face in a bin, placed upright into a cluttered shelf
    bx, by = -0.35, 0.55
    bin_geoms = "\n".join(
        [
            _box("bin_floor", (bx, by, 0.005), (0.13, 0.11, 0.005)),
            _box("bin_wall_front", (bx, by - 0.115, 0.045), (0.13, 0.005, 0.045)),
            _box("bin_wall_back", (bx, by + 0.115, 0.045), (0.13, 0.005, 0.045)),
            _box("bin_wall_left", (bx - 0.135, by, 0.045), (0.005, 0.12, 0.045)),
            _box("bin_wall_right", (bx + 0.135, by, 0.045), (0.005, 0.12, 0.045)),
        ]
    )
    # a cluttered shelf board with a back panel: open above and at the front, so the
    # receiving arm can place from above between the clutter
    sx, sy = 0.38, 0.68
    shelf_geoms = "\n".join(
        [
            _box("shelf_base", (sx, sy, 0.075), (0.2, 0.10, 0.075)),
            _box("shelf_back", (sx, sy + 0.11, 0.2), (0.2, 0.01, 0.2)),
            _box("clutter_box_l", (sx - 0.14, sy + 0.02, 0.2), (0.04, 0.05, 0.05)),
            '    <geom name="clutter_can_r" class="fixture" type="cylinder" '
            f'pos="{_fmt((sx + 0.14, sy + 0.01, 0.21))}" size="0.035 0.06" rgba="0.5 0.6 0.5 1"/>',
            _box("clutter_box_back", (sx, sy + 0.075, 0.18), (0.06, 0.02, 0.03)),
        ]
    )
    write_task(
        "bridge_brick",
        "hard",
        *bridge_parts(),
        init=((bx, by, 0.01 + 0.025 + 0.0005), axis_angle_to_quat((1, 0, 0), math.radians(90.0))),
        target=((sx, sy - 0.03, 0.15 + 0.0005), axis_angle_to_quat((0, 0, 1), math.radians(10.0))),
        fixtures=bin_geoms + "\n" + shelf_geoms,
    )
    for n in ("cup", "t_brick", "bridge_brick"):
        print("wrote", TASK_DIR / f"{n}.xml")


if __name__ == "__main__":
    main()
