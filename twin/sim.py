"""The twin: MuJoCo physics of cell + task at 2 ms with the UR12e servo emulation."""

from __future__ import annotations

import mujoco
import numpy as np

from twin.cell import ARMS, UR12E_VMAX
from twin.gripper import gripper_geometry
from twin.poses import mat_to_quat, pose_to_T
from twin.scene import Scene, build_scene
from twin.servo import JointServo, response_from_cell

#: [rad/s^2] acceleration limit of the servo's own profile for large setpoint jumps
SERVO_AMAX = np.array([6.0, 6.0, 8.0, 12.0, 12.0, 12.0])
GRIPPER_CLOSE_CMD = -0.02  #: [m] commanded past closed so the pads squeeze at the force limit
#: collision flags the twin's physics runs with (docs/realtime.md, "The twin's servo"): multi-
#: point convex collision (multiccd) is off: on a convex mesh resting on a thin cylinder (a
#: suite stand's plate) it produced contacts 42 mm deep for one step, which launched a placed
#: bottle off its stand at 1.2 m/s (suite_easy_12); single-point convex contacts do not
DISABLE_FLAGS = int(mujoco.mjtDisableBit.mjDSBL_MULTICCD)
#: the pads touch the object's mesh parts through 3 x 6 cells of 6.7 x 6.7 mm
#: (twin.scene.grid_pad_contacts): several points over a face instead of one corner
PAD_GRID = (3, 6)


def site_pose(data: mujoco.MjData, site: int) -> np.ndarray:
    """T_world_site (4, 4) from computed kinematics."""
    T = np.eye(4)
    T[:3, :3] = data.site_xmat[site].reshape(3, 3)
    T[:3, 3] = data.site_xpos[site]
    return T


def set_free_pose(data: mujoco.MjData, qpos_adr: int, T_world_body: np.ndarray) -> None:
    """Write a pose (4, 4) into a free joint's 7 qpos values (position, quaternion wxyz)."""
    data.qpos[qpos_adr : qpos_adr + 3] = T_world_body[:3, 3]
    data.qpos[qpos_adr + 3 : qpos_adr + 7] = mat_to_quat(T_world_body[:3, :3])


class Twin:
    """Cell + task in MuJoCo. Joint setpoints go through `JointServo`; `step()` advances 2 ms."""

    def __init__(self, task, cell=None, scene: Scene | None = None):
        self.scene = (
            scene if scene is not None else build_scene(task, cell, pad_grid=PAD_GRID, feet=True)
        )
        self.model = self.scene.model
        self.model.opt.disableflags |= DISABLE_FLAGS
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        cell = self.scene.cell  # its `servo:` section, if any (calibration writes it)
        self.servos = {
            a: JointServo(
                np.zeros(6),
                UR12E_VMAX,
                SERVO_AMAX,
                self.dt,
                response=response_from_cell(cell, self.dt),
            )  # fmt: skip
            for a in ARMS
        }
        #: callables observer(twin) run after every physics step (twin.holds.HoldWatch)
        self.observers: list = []
        self.reset()

    # --- state ---------------------------------------------------------------------------
    def reset(self) -> None:
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("home").id)
        for a in ARMS:
            self.servos[a].reset(self.get_q(a))
        mujoco.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def get_q(self, arm: str) -> np.ndarray:
        return self.data.qpos[self.scene.arms[arm].qpos].copy()

    def get_qd(self, arm: str) -> np.ndarray:
        return self.data.qvel[self.scene.arms[arm].dof].copy()

    def set_q(self, arm: str, q) -> None:
        """Teleport an arm (zero velocity) and hold it there."""
        ix = self.scene.arms[arm]
        self.data.qpos[ix.qpos] = q
        self.data.qvel[ix.dof] = 0.0
        self.servos[arm].reset(np.asarray(q, float))
        self.data.ctrl[ix.act_pos] = q
        self.data.ctrl[ix.act_vel] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def command(self, arm: str, q, qd=None) -> None:
        """A joint setpoint (6,) [rad] with optional velocity feed-forward (6,) [rad/s]."""
        self.servos[arm].command(np.asarray(q, float), None if qd is None else np.asarray(qd))

    def gripper(self, arm: str, close: bool, width: float | None = None) -> None:
        """Close (squeeze at the force limit) or open (to `width` [m], default full stroke)."""
        ix = self.scene.arms[arm]
        if close:
            self.data.ctrl[ix.act_gripper] = GRIPPER_CLOSE_CMD
        else:
            self.data.ctrl[ix.act_gripper] = gripper_geometry().stroke if width is None else width

    def set_gripper_width(self, arm: str, width: float) -> None:
        """Teleport the fingers to an opening `width` [m] and command it."""
        ix = self.scene.arms[arm]
        self.data.qpos[ix.gripper_qpos] = width / 2
        self.data.ctrl[ix.act_gripper] = width
        mujoco.mj_forward(self.model, self.data)

    def gripper_width(self, arm: str) -> float:
        return float(self.data.ten_length[self.scene.arms[arm].width_tendon])

    def object_pose(self) -> np.ndarray:
        """T_world_object (4, 4)."""
        a = self.scene.object_qpos
        return pose_to_T(self.data.qpos[a : a + 3], self.data.qpos[a + 3 : a + 7])

    def world_poses(self) -> dict:
        """What the twin publishes on world/objects: name -> (pos (3,), quat wxyz (4,)) of
        the object and the task's target (copies)."""
        a, q, tb = self.scene.object_qpos, self.data.qpos, self.scene.target_body
        return {
            "object": (q[a : a + 3].copy(), q[a + 3 : a + 7].copy()),
            "target": (self.data.xpos[tb].copy(), self.data.xquat[tb].copy()),
        }

    def set_object_pose(self, T_world_object: np.ndarray) -> None:
        set_free_pose(self.data, self.scene.object_qpos, T_world_object)
        self.data.qvel[self.scene.object_dof : self.scene.object_dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def site_pose(self, site: int) -> np.ndarray:
        return site_pose(self.data, site)

    def grasp_pose(self, arm: str) -> np.ndarray:
        """T_world_grasp (4, 4) of an arm's gripper."""
        return self.site_pose(self.scene.arms[arm].grasp_site)

    # --- time ----------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance n periods of 2 ms, updating the servo references each period.

        A period's reference (q_ref, qd_ref) is where the joint is to be at the END of the
        period, as servoJ's target with t = 2 ms: the joint servo is given the reference at
        the period's start, q_ref - qd_ref * dt, with qd_ref as feed-forward (the actuator
        inputs are constant over a physics step). Given q_ref itself, a joint on its
        trajectory ended each period one period ahead of its setpoint (6 mrad at 3 rad/s),
        which the executor read as tracking error."""
        d, dt = self.data, self.dt
        for _ in range(n):
            for a in ARMS:
                ix = self.scene.arms[a]
                q_ref, qd_ref = self.servos[a].update()
                d.ctrl[ix.act_pos] = q_ref - qd_ref * dt
                d.ctrl[ix.act_vel] = qd_ref
            mujoco.mj_step(self.model, d)
            for obs in self.observers:
                obs(self)

    def contacts(self) -> list[tuple[str, str, float]]:
        """Active contacts as (geom1 name, geom2 name, distance)."""
        m = self.model
        return [
            (m.geom(c.geom1).name, m.geom(c.geom2).name, float(c.dist)) for c in self.data.contact
        ]
