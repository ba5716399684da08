"""A small MuJoCo scene for grasp checks: the gripper welded to a mocap target, object free.

The object body frame is its centre of mass (the frame of GraspObject); its geoms are the
convex parts as mesh geoms. The gripper comes from mjcf/gripper/gripper.xml (attached under
the prefix `g/`), so the pad contact settings of docs/libraries.md §5 hold unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from link.protocol import PERIOD_S
from twin.gripper import GRIPPER_XML

from .objects import GraspObject


@dataclass
class GraspScene:
    """Compiled scene plus the ids the checks need."""

    model: mujoco.MjModel
    data: mujoco.MjData
    object_geoms: np.ndarray  #: (K,) geom ids of the object parts
    pad_geoms: np.ndarray  #: (2,) geom ids of the pads
    gripper_geoms: np.ndarray  #: (M,) collision geom ids of the gripper (pads included)
    finger_qadr: np.ndarray  #: (2,) qpos addresses of the finger slide joints
    finger_dadr: np.ndarray  #: (2,) dof addresses of the finger slide joints
    obj_qadr: int  #: qpos address of the object free joint
    obj_dadr: int  #: dof address of the object free joint
    obj_body: int  #: body id of the object
    hand_body: int  #: body id of the gripper base
    hand_qadr: int  #: qpos address of the hand free joint (welded to the mocap target)

    def set_grasp(self, T_obj_grasp: np.ndarray, width: float) -> None:
        """Object at the origin, gripper at T_obj_grasp, fingers at opening `width` [m]."""
        m, d = self.model, self.data
        d.qpos[self.obj_qadr : self.obj_qadr + 7] = [0, 0, 0, 1, 0, 0, 0]
        d.qvel[:] = 0
        d.qpos[self.finger_qadr] = width / 2.0
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(T_obj_grasp[:3, :3]).reshape(-1))
        d.mocap_pos[0] = T_obj_grasp[:3, 3]
        d.mocap_quat[0] = q
        d.qpos[self.hand_qadr : self.hand_qadr + 3] = T_obj_grasp[:3, 3]
        d.qpos[self.hand_qadr + 3 : self.hand_qadr + 7] = q
        mujoco.mj_kinematics(m, d)

    def contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """Gripper-object contacts now: (gripper geom id (C,), distance (C,) [m])."""
        m, d = self.model, self.data
        mujoco.mj_collision(m, d)
        n = d.ncon
        if n == 0:
            return np.zeros(0, int), np.zeros(0)
        g1 = d.contact.geom1[:n]
        g2 = d.contact.geom2[:n]
        dist = d.contact.dist[:n]
        obj1 = np.isin(g1, self.object_geoms)
        obj2 = np.isin(g2, self.object_geoms)
        sel = obj1 ^ obj2
        grip = np.where(obj1, g2, g1)
        return grip[sel], dist[sel]


def build_scene(obj: GraspObject, friction: float = 1.0) -> GraspScene:
    """Compile the check scene for one object (density from its mass and part volumes)."""
    s = mujoco.MjSpec()
    s.option.timestep = PERIOD_S  # the cell's physics step
    s.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    s.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    s.option.impratio = 100
    s.option.gravity = [0, 0, 0]
    # a driven hand: free body welded to a mocap target, so pads move with real velocities
    s.worldbody.add_body(name="hand_target", mocap=True)
    hand = s.worldbody.add_body(name="hand")
    hand.add_freejoint(name="hand_free")
    s.attach(mujoco.MjSpec.from_file(str(GRIPPER_XML)), prefix="g/", frame=hand.add_frame())
    s.add_equality(
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1="hand",
        name2="hand_target",
        solref=[0.01, 1.0],
    )
    body = s.worldbody.add_body(name="object")
    body.add_freejoint(name="object_free")
    vol = sum(p.mesh().volume for p in obj.parts)
    for k, p in enumerate(obj.parts):
        s.add_mesh(name=f"part{k}", uservert=p.vertices.reshape(-1).tolist())
        body.add_geom(
            name=f"part{k}",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=f"part{k}",
            density=obj.mass / vol,
            friction=[friction, 0.005, 0.0001],
            condim=4,
            group=3,
        )
    m = s.compile()
    d = mujoco.MjData(m)
    ogeom = np.array([m.geom(f"part{k}").id for k in range(len(obj.parts))])
    ggeom = np.array(
        [
            g
            for g in range(m.ngeom)
            if m.geom_group[g] == 3 and m.geom_contype[g] and g not in set(ogeom)
        ]
    )
    jn = ("g/finger_left_joint", "g/finger_right_joint")
    return GraspScene(
        model=m,
        data=d,
        object_geoms=ogeom,
        pad_geoms=np.array([m.geom("g/pad_left").id, m.geom("g/pad_right").id]),
        gripper_geoms=ggeom,
        finger_qadr=np.array([m.joint(j).qposadr[0] for j in jn]),
        finger_dadr=np.array([m.joint(j).dofadr[0] for j in jn]),
        obj_qadr=int(m.joint("object_free").qposadr[0]),
        obj_dadr=int(m.joint("object_free").dofadr[0]),
        obj_body=int(m.body("object").id),
        hand_body=int(m.body("g/gripper_base").id),
        hand_qadr=int(m.joint("hand_free").qposadr[0]),
    )
