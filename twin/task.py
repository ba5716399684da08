"""Task files (docs/files.md section 2): loading, validation, the object's geometry.

A task is one standalone MJCF file with fixtures, exactly one free body `object` (initial
pose) and one body `target` (target pose). `load_task` refuses a malformed file with a
`TaskError` whose message is one line naming the file and the problem.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from link.resources import SUITE_DIR, TASK_DIR
from twin.poses import pose_to_T

BUILTIN_TASKS = ("cup", "t_brick", "bridge_brick")
#: a task is met when the object ends within these of its target (docs/metrics.md, Exec %)
POS_TOL_M = 0.02  #: [m]
ANGLE_TOL_DEG = 15.0  #: [deg]
#: elements that make something in the scene move or deform: never allowed in a task file
_DEFORMABLE = ("composite", "flexcomp", "flex")


class TaskError(ValueError):
    """A task file that cannot be used; str() is one line: '<file>: <problem>'."""

    def __init__(self, path: Path | str, problem: str):
        self.path, self.problem = Path(path), problem
        super().__init__(f"{path}: {problem}")


def resolve_task_path(name_or_path: str | Path) -> Path:
    """A built-in task name (cup, t_brick, bridge_brick), a suite task name (suite_easy_00 ...
    suite_hard_19, from mjcf/tasks/suite/) or a path to a task file."""
    s = str(name_or_path)
    if s in BUILTIN_TASKS:
        return TASK_DIR / f"{s}.xml"
    if s.startswith("suite_") and "/" not in s and (SUITE_DIR / f"{s}.xml").exists():
        return SUITE_DIR / f"{s}.xml"
    p = Path(s)
    if p.suffix != ".xml" and not p.exists():
        raise TaskError(p, f"no such task; built-in tasks are {', '.join(BUILTIN_TASKS)}")
    return p


def _geom_mesh(m: mujoco.MjModel, gid: int) -> trimesh.Trimesh:
    """A geom as a triangle mesh in its own frame."""
    t, size = m.geom_type[gid], m.geom_size[gid]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size[:3])
    if t == G.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=32)
    if t == G.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(radius=size[0], height=2 * size[1], count=[16, 16])
    if t == G.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if t == G.mjGEOM_ELLIPSOID:
        s = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        s.apply_scale(size[:3])
        return s
    if t == G.mjGEOM_MESH:
        mid = m.geom_dataid[gid]
        v0, nv = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        f0, nf = m.mesh_faceadr[mid], m.mesh_facenum[mid]
        return trimesh.Trimesh(m.mesh_vert[v0 : v0 + nv].copy(), m.mesh_face[f0 : f0 + nf].copy())
    raise ValueError(f"geom type {t} has no finite surface")


def geom_mesh_in_body(m: mujoco.MjModel, gid: int) -> trimesh.Trimesh:
    """A geom's mesh expressed in its body's frame."""
    mesh = _geom_mesh(m, gid)
    mesh.apply_transform(pose_to_T(m.geom_pos[gid], m.geom_quat[gid]))
    return mesh


@dataclass(frozen=True)
class Task:
    """A validated task file."""

    name: str
    path: Path
    difficulty: str
    T_world_object_init: np.ndarray  #: (4, 4) initial object pose
    T_world_object_target: np.ndarray  #: (4, 4) target object pose
    spec_xml: str  #: the file's text

    def spec(self) -> mujoco.MjSpec:
        """A fresh MjSpec of the task file (meshes resolve relative to the file)."""
        spec = mujoco.MjSpec.from_file(str(self.path))
        return spec

    @cached_property
    def model(self) -> mujoco.MjModel:
        return self.spec().compile()

    def object_geom_ids(self) -> list[int]:
        m = self.model
        bid = m.body("object").id
        return [g for g in range(m.ngeom) if m.geom_bodyid[g] == bid and m.geom_contype[g] != 0]

    def object_parts(self) -> list[trimesh.Trimesh]:
        """The object's convex collision parts, each a mesh in the object body frame."""
        return [geom_mesh_in_body(self.model, g) for g in self.object_geom_ids()]

    def object_mesh(self) -> trimesh.Trimesh:
        """The object's surface (union of its parts, concatenated) in the object body frame."""
        return trimesh.util.concatenate(self.object_parts())

    @property
    def object_mass(self) -> float:
        return float(self.model.body("object").mass[0])

    @property
    def reorientation_deg(self) -> float:
        """Angle [deg] between the initial and the target orientation."""
        R = self.T_world_object_init[:3, :3].T @ self.T_world_object_target[:3, :3]
        return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def _check_xml(path: Path) -> ET.Element:
    try:
        root = ET.fromstring(path.read_text())
    except FileNotFoundError:
        raise TaskError(path, "file not found") from None
    except ET.ParseError as e:
        raise TaskError(path, f"malformed XML ({e})") from None
    if root.tag != "mujoco":
        raise TaskError(path, f"root element is <{root.tag}>, expected <mujoco>")
    bodies = {n: [b for b in root.iter("body") if b.get("name") == n] for n in ("object", "target")}
    if not bodies["object"]:
        raise TaskError(path, "no body named 'object'")
    if len(bodies["object"]) > 1:
        raise TaskError(path, f"{len(bodies['object'])} bodies named 'object', expected one")
    if not bodies["target"]:
        raise TaskError(path, "no body named 'target' (the target pose)")
    if len(bodies["target"]) > 1:
        raise TaskError(path, f"{len(bodies['target'])} bodies named 'target', expected one")
    obj = bodies["object"][0]
    if obj.find("freejoint") is None and not any(
        j.get("type") == "free" for j in obj.findall("joint")
    ):
        raise TaskError(path, "body 'object' has no <freejoint/>")
    _check_static(path, root, obj)
    for mesh in root.iter("mesh"):
        f = mesh.get("file")
        if f is not None and not (path.parent / f).exists():
            raise TaskError(path, f"mesh file '{f}' not found (relative to the task file)")
    return root


def _check_static(path: Path, root: ET.Element, obj: ET.Element) -> None:
    """Fixtures must be static: no joint outside 'object' (a second free body, a hinged
    door, a slider), no deformable element."""
    in_object = {id(e) for e in obj.iter()}
    parent = {id(c): p for p in root.iter() for c in p}
    for j in root.iter():
        if j.tag not in ("joint", "freejoint") or id(j) in in_object:
            continue
        b = parent.get(id(j))
        while b is not None and b.tag != "body":
            b = parent.get(id(b))
        where = f"body '{b.get('name', '(unnamed)')}'" if b is not None else "the world"
        kind = "free" if j.tag == "freejoint" else j.get("type", "hinge")
        raise TaskError(
            path,
            f"{where} has a {kind} joint: fixtures must be static (only 'object' may move)",
        )
    for tag in _DEFORMABLE:
        if root.find(f".//{tag}") is not None:
            raise TaskError(path, f"<{tag}> in the scene: fixtures must be static and rigid")


def load_task(
    name_or_path: str | Path, *, table_xy=None, table_size_xy=None, stroke: float | None = None
) -> Task:
    """Load and validate a task. Raises TaskError (one line) on any problem.

    table_xy / table_size_xy: [m] table top centre and extents (default: the cell config);
    stroke: [m] gripper stroke (default: the gripper model).
    """
    path = resolve_task_path(name_or_path)
    root = _check_xml(path)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        m = spec.compile()
    except ValueError as e:
        raise TaskError(path, f"MuJoCo refused the model: {' '.join(str(e).split())}") from None
    obj, tgt = m.body("object"), m.body("target")
    for j in range(m.njnt):  # also what an <include> brought in
        if m.body_rootid[m.jnt_bodyid[j]] != obj.id:
            name = m.body(m.jnt_bodyid[j]).name or "(unnamed)"
            raise TaskError(
                path, f"body '{name}' has a joint: fixtures must be static (only 'object' may move)"
            )
    if m.nflex:
        raise TaskError(path, "a deformable (flex) in the scene: fixtures must be static and rigid")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    T0 = pose_to_T(d.xpos[obj.id], d.xquat[obj.id])
    T1 = pose_to_T(d.xpos[tgt.id], d.xquat[tgt.id])
    ids = [g for g in range(m.ngeom) if m.geom_bodyid[g] == obj.id and m.geom_contype[g] != 0]
    if not ids:
        raise TaskError(path, "body 'object' has no collision geoms")
    for g in range(m.ngeom):
        if m.geom_bodyid[g] == tgt.id and (m.geom_contype[g] or m.geom_conaffinity[g]):
            raise TaskError(path, "geoms of 'target' must be visual only (contype=conaffinity=0)")
    if table_xy is None or table_size_xy is None or stroke is None:
        from twin.cell import load_cell
        from twin.gripper import gripper_geometry

        cell = load_cell()
        table_xy = cell.table_center_xy if table_xy is None else table_xy
        table_size_xy = cell.table_size_xy if table_size_xy is None else table_size_xy
        stroke = gripper_geometry().stroke if stroke is None else stroke
    lo, hi = np.asarray(table_xy) - np.asarray(table_size_xy) / 2, None
    hi = np.asarray(table_xy) + np.asarray(table_size_xy) / 2
    for label, T in (("initial", T0), ("target", T1)):
        if np.any(T[:2, 3] < lo) or np.any(T[:2, 3] > hi) or T[2, 3] < -0.01:
            raise TaskError(path, f"object's {label} position {T[:3, 3].round(3)} is off the table")
    parts = [geom_mesh_in_body(m, g) for g in ids]
    mesh = trimesh.util.concatenate(parts)
    extents = np.sort(mesh.bounding_box_oriented.primitive.extents)
    if extents[0] > stroke:
        raise TaskError(
            path,
            f"object is {extents[0] * 1000:.0f} mm in its thinnest direction, wider than the "
            f"gripper stroke ({stroke * 1000:.0f} mm)",
        )
    diff = "unspecified"
    for t in root.iter("text"):
        if t.get("name") == "difficulty":
            diff = t.get("data", diff)
    return Task(
        name=path.stem,
        path=path,
        difficulty=diff,
        T_world_object_init=T0,
        T_world_object_target=T1,
        spec_xml=path.read_text(),
    )
