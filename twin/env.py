"""The twin as a `dm_env.Environment` (docs/perception.md, "The twin as an environment").

`TwinEnv(task)` wraps `twin.sim.Twin`: an action is both arms' joint position targets and
both grippers' commands, held for `substeps` physics periods of the twin's control period
(2 ms, the servoJ period the executor streams at); an observation is the arms' joint
positions and velocities, the pad openings and the object's pose (and, with `cameras=True`,
a noisy depth image per camera of the cell config, twin.cameras). The reward is the negative
pose error of the object to the task's target, each term divided by its tolerance; the
episode terminates once the object lies within POS_TOL_M and ANGLE_TOL_DEG of the target
(the executor's success rule) and is truncated after `max_steps`.

    env = TwinEnv("cup")
    ts = env.reset()
    while not ts.last():
        ts = env.step(policy(ts.observation))
"""

from __future__ import annotations

import dm_env
import numpy as np
from dm_env import specs

from twin.cell import ARMS, UR12E_Q_MAX, UR12E_Q_MIN
from twin.poses import pose_error
from twin.sim import Twin
from twin.task import ANGLE_TOL_DEG, POS_TOL_M  # the task's tolerances (Exec %, the episode)

CONTROL_PERIOD_S = 0.002  #: [s] the twin's control period (one physics step, 500 Hz)
GRIPPER_CLOSE = 0.5  #: a gripper command at or above this closes the gripper, below opens it


def pose_reward(e_pos_m: float, e_rot_deg: float) -> float:
    """-(e_pos / POS_TOL_M + e_rot / ANGLE_TOL_DEG): 0 at the target, -2 at both tolerances."""
    return -(e_pos_m / POS_TOL_M + e_rot_deg / ANGLE_TOL_DEG)


class TwinEnv(dm_env.Environment):
    """A dm_env over the twin of one task (`task`: a Task, a built-in name or a path).

    Action (a dict): `q_left`, `q_right` (6,) [rad] joint position targets within the joint
    ranges (the twin's servo moves toward them at the UR12e's speed and acceleration
    limits); `gripper_left`, `gripper_right` () in [0, 1]: >= GRIPPER_CLOSE closes
    (squeezes at the force limit), below opens to the full stroke.
    Observation (a dict): `q_<arm>`, `qd_<arm>` (6,) [rad, rad/s], `gripper_width_<arm>`
    () [m], `object_pos` (3,) [m], `object_quat` (4,) wxyz, `target_pos`, `target_quat`;
    with cameras, `depth_<camera>` (H, W) float32 [m], 0 where the camera has no depth.
    Each step runs `substeps` periods of CONTROL_PERIOD_S; `max_steps` steps end the
    episode by truncation (discount 1)."""

    def __init__(
        self,
        task,
        cell=None,
        substeps: int = 1,
        max_steps: int = 5000,
        cameras: bool = False,
        seed: int = 0,
    ):
        if substeps < 1 or max_steps < 1:
            raise ValueError("substeps and max_steps must be at least 1")
        self.twin = Twin(task, cell)
        if abs(self.twin.dt - CONTROL_PERIOD_S) > 1e-12:
            raise ValueError(f"the twin's timestep {self.twin.dt} s is not {CONTROL_PERIOD_S} s")
        self.substeps = int(substeps)
        self.max_steps = int(max_steps)
        self.task = self.twin.scene.task
        self._cams = None
        if cameras:
            from twin.cameras import CameraRig

            self._cams = CameraRig(self.twin.scene)
        self._seed = int(seed)
        self._episode = 0
        self._steps = 0
        self._reset_next = True

    # --- specs -------------------------------------------------------------------------
    def action_spec(self) -> dict:
        out = {}
        for a in ARMS:
            out[f"q_{a}"] = specs.BoundedArray(
                (6,), np.float64, UR12E_Q_MIN, UR12E_Q_MAX, name=f"q_{a}"
            )
        for a in ARMS:
            out[f"gripper_{a}"] = specs.BoundedArray((), np.float64, 0.0, 1.0, f"gripper_{a}")
        return out

    def observation_spec(self) -> dict:
        out = {}
        for a in ARMS:
            out[f"q_{a}"] = specs.Array((6,), np.float64, f"q_{a}")
            out[f"qd_{a}"] = specs.Array((6,), np.float64, f"qd_{a}")
            out[f"gripper_width_{a}"] = specs.Array((), np.float64, f"gripper_width_{a}")
        for what in ("object", "target"):
            out[f"{what}_pos"] = specs.Array((3,), np.float64, f"{what}_pos")
            out[f"{what}_quat"] = specs.Array((4,), np.float64, f"{what}_quat")
        if self._cams is not None:
            for cam in self._cams.cameras:
                out[f"depth_{cam.name}"] = specs.BoundedArray(
                    (cam.height, cam.width), np.float32, 0.0, np.inf, f"depth_{cam.name}"
                )
        return out

    def reward_spec(self):
        return specs.Array((), np.float64, "reward")

    # --- episodes ----------------------------------------------------------------------
    def reset(self) -> dm_env.TimeStep:
        """The twin back at home (arms at home, grippers open, the object at its initial
        pose)."""
        self.twin.reset()
        self._steps = 0
        self._episode += 1
        self._reset_next = False
        return dm_env.restart(self._observation())

    def step(self, action) -> dm_env.TimeStep:
        if self._reset_next:
            return self.reset()
        tw = self.twin
        for a in ARMS:
            q = np.clip(np.asarray(action[f"q_{a}"], float), UR12E_Q_MIN, UR12E_Q_MAX)
            tw.command(a, q)
            tw.gripper(a, close=float(action[f"gripper_{a}"]) >= GRIPPER_CLOSE)
        tw.step(self.substeps)
        self._steps += 1
        obs = self._observation()
        e_pos, e_rot = self.errors()
        reward = pose_reward(e_pos, e_rot)
        if e_pos <= POS_TOL_M and e_rot <= ANGLE_TOL_DEG:
            self._reset_next = True
            return dm_env.termination(reward, obs)
        if self._steps >= self.max_steps:
            self._reset_next = True
            return dm_env.truncation(reward, obs)
        return dm_env.transition(reward, obs)

    def errors(self) -> tuple[float, float]:
        """(position [m], angle [deg]) error of the object to the task's target now."""
        return pose_error(self.twin.object_pose(), self.task.T_world_object_target)

    def _observation(self) -> dict:
        tw = self.twin
        obs = {}
        for a in ARMS:
            obs[f"q_{a}"] = tw.get_q(a)
            obs[f"qd_{a}"] = tw.get_qd(a)
            obs[f"gripper_width_{a}"] = np.float64(tw.gripper_width(a))
        poses = tw.world_poses()
        for what in ("object", "target"):
            pos, quat = poses[what]
            obs[f"{what}_pos"] = pos.astype(np.float64)
            obs[f"{what}_quat"] = quat.astype(np.float64)
        if self._cams is not None:
            seed = self._seed + 1_000_003 * self._episode + self._steps
            for cam, img in zip(
                self._cams.cameras, self._cams.depth_images(tw.data, seed=seed), strict=True
            ):
                obs[f"depth_{cam.name}"] = img
        return obs

    def close(self) -> None:
        if self._cams is not None:
            self._cams.close()
