"""Compose the cell (table, two UR12e arms with grippers) and a task into one MuJoCo model.

The arm and the gripper are each defined once (mjcf/ur12e, mjcf/gripper) and attached twice
with `left/` and `right/` prefixes; base poses, table and home come from the cell config.
The task file is the root spec, so its names (`object`, `target`, fixtures) are kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from twin.cell import ARMS, JOINT_NAMES, MJCF_DIR, CellConfig, load_cell
from twin.task import Task, load_task

UR12E_XML = MJCF_DIR / "ur12e" / "ur12e.xml"
CELL_XML = MJCF_DIR / "cell" / "cell.xml"
TABLE_GEOM = "table"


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
    return root


def build_scene(task: Task | str, cell: CellConfig | None = None) -> Scene:
    """Compile cell + task. `task` is a Task or a built-in name / path."""
    cell = load_cell() if cell is None else cell
    task = load_task(task) if not isinstance(task, Task) else task
    spec = build_spec(task, cell)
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
        [g for g in range(m.ngeom) if m.geom_bodyid[g] == obj.id and m.geom_contype[g]]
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
