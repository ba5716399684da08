"""Replay a plan in the twin's physics in this process (no Zenoh): the quick Exec % check.

The same Twin (MuJoCo model, servo emulation, gripper) as `make sim`, driven sample by sample
from the plan at 2 ms; gripper phases close or open and wait for the fingers like the twin
server does. Used by the paper-table benchmark and by tests; `make sim` is the real thing
(separate processes, Zenoh, the streaming executor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from executor.metrics import ANGLE_TOL_DEG, POS_TOL_M, pose_error
from planner.plan import Plan
from twin.server import GRIP_EMPTY_WIDTH
from twin.sim import Twin

GRIP_WAIT_STEPS = 250  #: [2 ms] time given to a gripper phase (0.5 s)
SETTLE_STEPS = 500  #: [2 ms] after the last phase, before the final pose is read (1 s)


@dataclass
class Replay:
    final_pos_err_m: float
    final_angle_err_deg: float
    dropped: bool  #: a gripper that should hold the object closed on nothing or lost it
    max_track_err_rad: float
    T_world_object: np.ndarray  #: final object pose

    @property
    def exec_success(self) -> bool:
        """DESIGN 9 Exec: within 2 cm and 15 deg of the target and never dropped."""
        return (
            not self.dropped
            and self.final_pos_err_m <= POS_TOL_M
            and self.final_angle_err_deg <= ANGLE_TOL_DEG
        )


def replay_plan(plan: Plan, twin: Twin | None = None) -> Replay:
    """Run plan in a fresh (or the given, reset) twin of plan.task; returns the outcome."""
    tw = twin or Twin(plan.task)
    if twin is not None:
        tw.reset()
    for a, q in plan.q_start.items():
        tw.set_q(a, q)
    tw.step(50)
    holding: set[str] = set()
    dropped, worst = False, 0.0
    for ph in plan.phases:
        if ph.is_motion:
            for i in range(1, len(ph.t)):
                for a in ph.arms:
                    tw.command(a, ph.q[a][i], ph.qd[a][i])
                tw.step()
                worst = max(worst, *(np.abs(tw.get_q(a) - ph.q[a][i]).max() for a in ph.arms))
                if holding and i % 25 == 0:
                    dropped |= any(tw.gripper_width(a) <= GRIP_EMPTY_WIDTH for a in holding)
        else:
            a = ph.arms[0]
            close = ph.kind == "grip"
            tw.gripper(a, close=close, width=ph.width)
            tw.step(GRIP_WAIT_STEPS)
            if close:
                holding.add(a)
                dropped |= tw.gripper_width(a) <= GRIP_EMPTY_WIDTH
            else:
                holding.discard(a)
    tw.step(SETTLE_STEPS)
    T = tw.object_pose()
    pos, ang = pose_error(T, tw.scene.task.T_world_object_target)
    return Replay(pos, ang, dropped, worst, T)
