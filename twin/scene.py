"""Compose the cell (table, two UR12e arms with grippers) and a task into one MuJoCo model.

The arm and the gripper are each defined once (mjcf/ur12e, mjcf/gripper) and attached twice
with `left/` and `right/` prefixes; base poses, table and home come from the cell config.
The task file is the root spec, so its names (`object`, `target`, fixtures) are kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from link.resources import CELL_XML, UR12E_XML
from twin.cameras import add_cameras
from twin.cell import ARMS, JOINT_NAMES, CellConfig, load_cell
from twin.task import Task, load_task

#: contype/conaffinity bits of the twin's pad contact grid (`grid_pad_contacts`): the default
#: bit 1 for everything else, PAD_BIT on the whole pads, GRID_BIT between the grid cells and
#: the object's mesh parts
PAD_BIT, GRID_BIT = 4, 2
#: contype of the twin's contact feet on the object's mesh parts (`hull_feet`): they touch
#: what has bit 1 (fixtures, table, arm links), never the pads or their grid
FOOT_BIT = 8
FOOT_RADIUS = 0.001  #: [m]
FOOT_MIN_FACET = 1e-4  #: [m^2] hull facets that get feet: those an object can rest on
FOOT_MAX = 64  #: feet per mesh part at most (the largest facets first)
TABLE_GEOM = "table"


def geom_label(m: mujoco.MjModel, g: int) -> str:
    """A geom's name, or for an unnamed one (a task file need not name its geoms) its body's
    name and its index within that body: 'tray geom 3'."""
    name = m.geom(int(g)).name
    if name:
        return name
    b = int(m.geom_bodyid[g])
    body = m.body(b).name or f"body {b}"
    return f"{body} geom {int(g) - int(m.body_geomadr[b])}"


@dataclass(frozen=True)
class ArmIndex:
    """Addresses of one arm in the composed model."""

    qpos: np.ndarray  #: (6,) qpos addresses of the arm joints
    dof: np.ndarray  #: (6,) dof addresses
    act_pos: np.ndarray  #: (6,) position-servo actuator ids
    act_vel: np.ndarray  #: (6,) velocity feed-forward actuator ids
    act_gripper: int  #: gripper actuator id
    gripper_qpos: np.ndarray  #: (2,) finger joint qpos addresses
    width_tendon: int  #: tendon id of the pad opening width
    flange_site: int
    grasp_site: int
    tcp_site: int
    body_ids: np.ndarray  #: all bodies of the arm and its gripper
    pad_geoms: np.ndarray  #: (2,) finger pad geom ids


@dataclass(frozen=True)
class Scene:
    """A compiled cell + task model with its index maps."""

    model: mujoco.MjModel
    task: Task
    cell: CellConfig
    arms: dict[str, ArmIndex]
    object_body: int
    object_qpos: int  #: qpos address of the object's free joint (7 values: pos, quat wxyz)
    object_dof: int
    target_body: int
    object_geoms: np.ndarray
    scene_geoms: np.ndarray  #: static collision geoms: table and fixtures

    def home_qpos(self) -> np.ndarray:
        return self.model.key("home").qpos.copy()


def _arm_spec(gripper_xml) -> mujoco.MjSpec:
    arm = mujoco.MjSpec.from_file(str(UR12E_XML))
    grip = mujoco.MjSpec.from_file(str(gripper_xml))
    arm.site("flange").attach_body(grip.body("gripper_base"), "gripper/", "")
    for key in list(arm.keys):
        arm.delete(key)
    return arm


def build_spec(task: Task, cell: CellConfig) -> mujoco.MjSpec:
    """The composed MjSpec (not compiled)."""
    root = task.spec()
    base = mujoco.MjSpec.from_file(str(CELL_XML))
    # physics options and visual settings come from the cell, whatever the task file says
    for f in ("timestep", "integrator", "cone", "impratio"):
        setattr(root.option, f, getattr(base.option, f))
    root.visual.global_.offwidth = base.visual.global_.offwidth
    root.visual.global_.offheight = base.visual.global_.offheight
    root.visual.global_.azimuth = base.visual.global_.azimuth
    root.visual.global_.elevation = base.visual.global_.elevation
    root.visual.quality.shadowsize = base.visual.quality.shadowsize
    root.visual.headlight.ambient = base.visual.headlight.ambient
    root.visual.headlight.diffuse = base.visual.headlight.diffuse
    for key in list(root.keys):
        root.delete(key)
    root.attach(base, frame=root.worldbody.add_frame(), prefix="cell/")
    cx, cy = cell.table_center_xy
    sx, sy = cell.table_size_xy
    th = cell.table_thickness
    root.worldbody.add_geom(
        name=TABLE_GEOM,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[cx, cy, -th / 2],
        size=[sx / 2, sy / 2, th / 2],
        rgba=[0.55, 0.42, 0.30, 1.0],
        friction=[0.9, 0.005, 0.0001],
    )
    for name in ARMS:
        a = cell.arms[name]
        frame = root.worldbody.add_frame(pos=a.base_pos, quat=a.base_quat)
        frame.attach_body(_arm_spec(cell.gripper_model).body("base"), f"{name}/", "")
    add_cameras(root, cell.cameras)
    return root


def grid_pad_contacts(spec: mujoco.MjSpec, grid: tuple[int, int]) -> None:
    """The pads touch the object's mesh parts through a grid of cells (physics only).

    MuJoCo's convex collider gives one contact point per geom pair (multi-point convex
    collision is off in the twin, twin.sim.DISABLE_FLAGS). A mesh face pressed against a pad
    then touches it at one point, at a corner of the overlap that jumps from step to step.
    Squeezed at the two pads' points that sit at different heights, the object feels a
    couple that only friction can balance: in a 100 N grip on a 0.1 kg chevron all four pad
    contacts sat at the friction limit at rest (|f_t| = f_n), and the first acceleration of
    the lift slid the object 6-16 mm along the pads (suite_medium_19, then dropped at the
    handover). Each pad is split here into grid (ny along its width, nz along its height)
    boxes that tile it exactly, with the pad's contact settings; they collide only with the
    object's mesh geoms, and the whole pad no longer does (bits PAD_BIT / GRID_BIT). A mesh
    face then touches the pad at up to ny x nz points spread over the overlap, as a pressure
    distribution would. Box parts keep the whole pad: the box-box collider already gives
    the face's corner points (and a grid's seams would catch box edges). The geometry, the
    pads' ids and everything else that collides with the pads are unchanged."""
    ny, nz = grid
    for g in list(spec.geoms):
        name = g.name
        if not (name.endswith("gripper/pad_left") or name.endswith("gripper/pad_right")):
            continue
        hx, hy, hz = g.size
        for iy in range(ny):
            for iz in range(nz):
                g.parent.add_geom(
                    name=f"{name}_grid{iy}{iz}",
                    type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[hx, hy / ny, hz / nz],
                    pos=[g.pos[0], g.pos[1] - hy + hy / ny * (2 * iy + 1),
                         g.pos[2] - hz + hz / nz * (2 * iz + 1)],
                    quat=g.quat, friction=g.friction, condim=g.condim, solref=g.solref,
                    solimp=g.solimp, priority=g.priority, margin=g.margin, gap=g.gap,
                    contype=0, conaffinity=GRID_BIT, group=g.group, density=0, rgba=g.rgba,
                )  # fmt: skip
        g.contype, g.conaffinity = PAD_BIT, PAD_BIT | 1
    for g in spec.body("object").geoms:
        if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.contype:
            g.contype, g.conaffinity = GRID_BIT, 1


def _hull_planes(hull) -> list[tuple[np.ndarray, float, np.ndarray, float]]:
    """The facets of a convex hull: (unit normal, offset, vertex ids, area) per plane, the
    coplanar triangles merged."""
    n = hull.face_normals
    h = np.einsum("ij,ij->i", n, hull.vertices[hull.faces[:, 0]])
    out: list = []
    done = np.zeros(len(n), bool)
    for i in np.argsort(-hull.area_faces):
        if done[i]:
            continue
        same = ~done & (n @ n[i] > 1 - 1e-6) & (np.abs(h - h[i]) < 1e-6)
        done |= same
        out.append(
            (n[i], float(h[i]), np.unique(hull.faces[same]), float(hull.area_faces[same].sum()))
        )
    return out


def foot_centres(
    mesh, radius: float = FOOT_RADIUS, min_area: float = FOOT_MIN_FACET, limit: int = FOOT_MAX
) -> np.ndarray:
    """(n, 3) centres of spheres of `radius` inside the convex hull of `mesh`, one at each
    corner of each facet of at least `min_area`, tangent to the facet's plane and as close
    to its corner as the hull's other planes allow (largest facets first, at most `limit`).
    Resting on such a facet, the part touches a flat support at its corners."""
    hull = mesh.convex_hull
    planes = _hull_planes(hull)
    N = np.array([p[0] for p in planes])
    H = np.array([p[1] for p in planes])
    feet: list[np.ndarray] = []
    for n, _h, vid, area in sorted(planes, key=lambda p: -p[3]):
        if area < min_area:
            break
        V = hull.vertices[vid]
        centre = V.mean(0)
        for v in V:
            if np.linalg.norm(centre - v) < 2 * radius:
                continue
            # from the corner, tangent to the facet, pushed in along the facet by the other
            # planes it crosses (alternating projections within the facet's plane)
            c = v - radius * n
            for _ in range(8):
                over = N @ c + radius - H
                g = int(np.argmax(over))
                if over[g] <= 1e-7:
                    break
                d = -(N[g] - n * (N[g] @ n))
                c = c + d * over[g] / max(float(-(N[g] @ d)), 1e-9)
            if (N @ c + radius - H).max() > 1e-6:
                continue
            feet.append(c)
            if len(feet) >= limit:
                return np.array(feet)
    return np.array(feet).reshape(-1, 3)


def hull_feet(spec: mujoco.MjSpec, task: Task) -> int:
    """Spheres at the corners of the object's mesh parts' resting facets (physics only).

    MuJoCo's convex collider gives one contact point per geom pair (multi-point convex
    collision is off in the twin, twin.sim.DISABLE_FLAGS). A mesh part resting on a flat
    fixture then stands on one point that jumps between the corners of its face from step to
    step, and the object rocks and creeps: the suite's wedges slid 14-20 mm in 2 s at rest in
    their bins (suite_hard_08, suite_hard_18, suite_medium_08: picked off their planned
    grasp and dropped or missed at the regrasp) and one fell over where it was set
    (suite_medium_18, 179 deg). Small spheres (a sphere's contact with a box is exact)
    inside each mesh part at the corners of its hull facets give a resting face its corner
    points as the multi-point collider would, without its deep contacts on thin cylinders.
    They have no mass, touch what has contact bit 1 (fixtures, table, arm links) and never
    the pads.
    Returns the number of feet added."""
    from twin.task import geom_mesh_in_body

    m = task.model
    body = spec.body("object")
    # the object's colliding geoms, in the same order in the task's model and in the spec
    parts = list(zip(task.object_geom_ids(), [g for g in body.geoms if g.contype], strict=True))
    added = 0
    for k, (gid, ref) in enumerate(parts):
        if m.geom_type[gid] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        for i, c in enumerate(foot_centres(geom_mesh_in_body(m, gid))):
            body.add_geom(
                name=f"object_foot{k}_{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[FOOT_RADIUS, 0, 0], pos=c, density=0, group=4,
                friction=ref.friction, condim=ref.condim, solref=ref.solref, solimp=ref.solimp,
                priority=ref.priority, margin=ref.margin, gap=ref.gap,
                contype=FOOT_BIT, conaffinity=1, rgba=[0.9, 0.2, 0.2, 1],
            )  # fmt: skip
            added += 1
    return added


def build_scene(
    task: Task | str,
    cell: CellConfig | None = None,
    pad_grid: tuple[int, int] | None = None,
    feet: bool = False,
) -> Scene:
    """Compile cell + task. `task` is a Task or a built-in name / path. pad_grid: the pads
    touch mesh parts through a grid of (ny, nz) cells (`grid_pad_contacts`; the twin's
    physics); None: the pads as modelled (what the planner checks). feet: spheres at the
    corners of the mesh parts' resting facets (`hull_feet`; the twin's physics)."""
    cell = load_cell() if cell is None else cell
    task = load_task(task) if not isinstance(task, Task) else task
    spec = build_spec(task, cell)
    if pad_grid is not None:
        grid_pad_contacts(spec, pad_grid)
    if feet:
        hull_feet(spec, task)
    # the composed model's home keyframe (both arms at home, grippers open, object at its
    # initial pose): declared here, filled in after the one compile that gives the addresses
    spec.add_key(name="home")
    m = spec.compile()
    arms = {}
    for name in ARMS:
        p = f"{name}/"
        jids = [m.joint(p + j + "_joint").id for j in JOINT_NAMES]
        bodies = [b for b in range(m.nbody) if m.body(b).name.startswith(p)]
        arms[name] = ArmIndex(
            qpos=np.array([m.jnt_qposadr[j] for j in jids]),
            dof=np.array([m.jnt_dofadr[j] for j in jids]),
            act_pos=np.array([m.actuator(p + j).id for j in JOINT_NAMES]),
            act_vel=np.array([m.actuator(p + j + "_vel").id for j in JOINT_NAMES]),
            act_gripper=m.actuator(p + "gripper/fingers").id,
            gripper_qpos=np.array(
                [
                    m.jnt_qposadr[m.joint(p + f"gripper/finger_{s}_joint").id]
                    for s in ("left", "right")
                ]
            ),
            width_tendon=m.tendon(p + "gripper/width").id,
            flange_site=m.site(p + "flange").id,
            grasp_site=m.site(p + "gripper/grasp").id,
            tcp_site=m.site(p + "gripper/tcp").id,
            body_ids=np.array(bodies),
            pad_geoms=np.array([m.geom(p + f"gripper/pad_{s}").id for s in ("left", "right")]),
        )
    obj = m.body("object")
    jnt = m.body_jntadr[obj.id]
    obj_geoms = np.array(
        [
            g
            for g in range(m.ngeom)
            if m.geom_bodyid[g] == obj.id and m.geom_contype[g] and m.geom_contype[g] != FOOT_BIT
        ]
    )
    robot_bodies = set(np.concatenate([a.body_ids for a in arms.values()]).tolist())
    static = np.array(
        [
            g
            for g in range(m.ngeom)
            if m.body_weldid[m.geom_bodyid[g]] == 0
            and m.geom_bodyid[g] not in robot_bodies
            and (m.geom_contype[g] or m.geom_conaffinity[g])
        ]
    )
    key = m.key("home").id
    m.key_qpos[key] = m.qpos0
    m.key_ctrl[key] = 0.0
    for name in ARMS:
        m.key_qpos[key, arms[name].qpos] = cell.home(name)
        m.key_qpos[key, arms[name].gripper_qpos] = 0.07  # open
        m.key_ctrl[key, arms[name].act_pos] = cell.home(name)
        m.key_ctrl[key, arms[name].act_gripper] = 0.14
    return Scene(
        model=m,
        task=task,
        cell=cell,
        arms=arms,
        object_body=obj.id,
        object_qpos=int(m.jnt_qposadr[jnt]),
        object_dof=int(m.jnt_dofadr[jnt]),
        target_body=m.body("target").id,
        object_geoms=obj_geoms,
        scene_geoms=static,
    )
