"""Task files built through mujoco.MjSpec: the layout both generators write
(twin.builtin_tasks, twin.suite.generate), as docs/files.md describes it.

A task file holds `<custom>` texts (difficulty, ...), the default classes `object` (the
object's contact and density settings) and `fixture`, the fixtures as static world geoms,
the free body `object` (body frame = centre of mass) and the mocap body `target` with
see-through copies of the object's geoms. `task_spec` builds it, `task_text` writes it
(MjSpec's XML after a header comment).

Every number passes through `file_values` (6 significant digits) before it enters the
spec, and the generators settle and check the spec itself (compiled). MjSpec's XML holds 6
significant digits of the compiled, normalised quaternions, so a written file compiles to
the checked model within ~1e-6 (the built-ins: exactly). The committed task files are the
text of the earlier hand-written writer, kept because they are these models exactly
(tests/twin/test_suite.py, test_task_files.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

#: the `object` class: contact and friction settings of every object part
OBJECT_FRICTION = (1.0, 0.005, 0.0001)
OBJECT_CONDIM = 4
OBJECT_SOLREF = (0.004, 1.0)
OBJECT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
#: the `fixture` class
FIXTURE_FRICTION = (0.9, 0.005, 0.0001)
#: alpha of the target's see-through copy of the object
TARGET_ALPHA = 0.35
_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "mesh": mujoco.mjtGeom.mjGEOM_MESH,
}


def file_values(v) -> list[float]:
    """The numbers as a task file holds them: 6 significant digits, |x| < 1e-12 as 0."""
    return [float(f"{(0.0 if abs(x) < 1e-12 else float(x)) + 0.0:.6g}") for x in np.ravel(v)]


def rgba(s: str | Sequence[float]) -> list[float]:
    """An RGBA colour from "r g b a" or four numbers."""
    return [float(x) for x in (s.split() if isinstance(s, str) else s)]


@dataclass(frozen=True)
class Geom:
    """One geom of a task file: a primitive (pos, quat, size) or a mesh (by name)."""

    kind: str  #: box | cylinder | mesh
    pos: Sequence[float] = (0.0, 0.0, 0.0)
    quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0)
    size: Sequence[float] = ()  #: box: 3 half extents, cylinder: radius, half height
    mesh: str = ""  #: mesh asset name (kind == mesh)
    name: str = ""
    rgba: str | Sequence[float] | None = None  #: None: the class's


def add_geom(body, g: Geom, default=None, **extra):
    """Add g to body (an MjsBody) with the task file's numbers; extra: further geom fields."""
    kw = {}
    if g.kind != "mesh":
        kw.update(pos=file_values(g.pos), quat=file_values(g.quat))
        kw["size"] = [*file_values(g.size), *[0.0] * (3 - len(g.size))]
    else:
        kw["meshname"] = g.mesh
    if g.name:
        kw["name"] = g.name
    if g.rgba is not None:
        kw["rgba"] = rgba(g.rgba)
    if default is not None:
        kw["default"] = default
    return body.add_geom(type=_TYPES[g.kind], **kw, **extra)


def task_spec(
    name: str,
    texts: dict[str, str],
    density: float,
    parts: Sequence[Geom],
    object_rgba: str,
    init: tuple,
    target: tuple,
    fixtures: Sequence[Geom] = (),
    fixture_rgba: str | None = None,
    meshes: dict[str, bytes] | None = None,
) -> mujoco.MjSpec:
    """The task as an MjSpec. parts: the object's geoms in its body frame (named part<i>);
    init, target: (pos (3,), quat wxyz (4,)) of the object's body; meshes: file name ->
    STL bytes of the mesh assets (`<name>_part<i>` from `meshes/<name>_part<i>.stl`)."""
    s = mujoco.MjSpec()
    s.modelname = name
    for k, v in texts.items():
        s.add_text(name=k, data=v)
    obj = s.add_default("object", s.default)
    obj.geom.density = file_values([density])[0]
    obj.geom.friction = list(OBJECT_FRICTION)
    obj.geom.condim = OBJECT_CONDIM
    obj.geom.solref = list(OBJECT_SOLREF)
    obj.geom.solimp = list(OBJECT_SOLIMP)
    fix = s.add_default("fixture", s.default)
    fix.geom.friction = list(FIXTURE_FRICTION)
    if fixture_rgba is not None:
        fix.geom.rgba = rgba(fixture_rgba)
    if meshes:
        s.assets = dict(meshes)
        for i, g in enumerate(parts):
            if g.kind == "mesh":
                s.add_mesh(name=g.mesh, file=f"meshes/{name}_part{i}.stl")
    for f in fixtures:
        add_geom(s.worldbody, f, fix)
    (p0, q0), (p1, q1) = init, target
    body = s.worldbody.add_body(name="object", pos=file_values(p0), quat=file_values(q0))
    body.add_freejoint()
    for i, g in enumerate(parts):
        add_geom(body, Geom(g.kind, g.pos, g.quat, g.size, g.mesh, f"part{i}", object_rgba), obj)
    tgt = s.worldbody.add_body(name="target", mocap=True, pos=file_values(p1), quat=file_values(q1))
    see_through = [*rgba(object_rgba)[:3], TARGET_ALPHA]
    for g in parts:
        add_geom(
            tgt,
            Geom(g.kind, g.pos, g.quat, g.size, g.mesh, rgba=see_through),
            contype=0,
            conaffinity=0,
            group=2,
        )
    return s


def task_text(spec: mujoco.MjSpec, header: str) -> str:
    """The task file's text: the header (comment lines, without the comment marks) and
    MjSpec's XML."""
    lines = header.strip("\n").split("\n")
    comment = "<!-- " + "\n     ".join(lines) + " -->\n"
    return comment + spec.to_xml()
