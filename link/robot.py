"""The UR12e description, read from the one model file `mjcf/ur12e/ur12e.xml`.

Joint names, position limits (joint `range`), effort limits (joint `actuatorfrcrange`), the
published joint speed limits (`<custom><numeric name="ur12e_velocity_limit">`) and the DH
parameters (the body chain: body i+1 sits at (a_i, 0, d_i) rotated alpha_i about x) all come
from the compiled MJCF, so the planner, the twin and the bridges check the same numbers.
mjcf/ur12e/README.md says where each number comes from.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from link.resources import UR12E_XML

VELOCITY_NUMERIC = "ur12e_velocity_limit"
_BODIES = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link")
_BODIES += ("wrist_3_link",)


class RobotDescriptionError(ValueError):
    """The model file lacks something the description needs (names the file and the item)."""


@dataclass(frozen=True)
class ArmDescription:
    """One UR12e arm as the MJCF describes it."""

    joint_names: tuple[str, ...]  #: shoulder_pan, ..., wrist_3 (MJCF joint name minus _joint)
    q_min: np.ndarray  #: (6,) [rad]
    q_max: np.ndarray  #: (6,) [rad]
    vmax: np.ndarray  #: (6,) [rad/s] published joint speed limits
    effort: np.ndarray  #: (6,) [N m] published joint torque limits
    dh_d: np.ndarray  #: (6,) [m] standard DH d
    dh_a: np.ndarray  #: (6,) [m] standard DH a
    dh_alpha: np.ndarray  #: (6,) [rad] standard DH alpha
    source: str  #: the model file


def _ro(x) -> np.ndarray:
    a = np.array(x, dtype=float)
    a.setflags(write=False)
    return a


def read_description(path: str | Path = UR12E_XML) -> ArmDescription:
    """Compile the arm's MJCF and read the description out of it."""
    import mujoco

    path = Path(path)
    m = mujoco.MjModel.from_xml_path(str(path))
    names, q_min, q_max, effort = [], [], [], []
    for b in _BODIES:
        body = m.body(b)
        if body.jntnum[0] != 1:
            raise RobotDescriptionError(f"{path}: body {b} must carry exactly one joint")
        j = m.joint(int(body.jntadr[0]))
        if not m.jnt_limited[j.id] or not m.jnt_actfrclimited[j.id]:
            raise RobotDescriptionError(f"{path}: joint {j.name} needs range and actuatorfrcrange")
        names.append(j.name.removesuffix("_joint"))
        q_min.append(j.range[0])
        q_max.append(j.range[1])
        effort.append(m.jnt_actfrcrange[j.id][1])
    try:
        vmax = m.numeric(VELOCITY_NUMERIC).data
    except KeyError:
        raise RobotDescriptionError(f"{path}: no <numeric name={VELOCITY_NUMERIC!r}>") from None
    if vmax.shape != (6,) or np.any(vmax <= 0):
        raise RobotDescriptionError(f"{path}: {VELOCITY_NUMERIC} must be 6 positive numbers")
    # DH from the chain: the child of body i sits at (a_i, 0, d_i), rotated alpha_i about x;
    # the flange site closes the chain (a_6 = 0, d_6, alpha_6 = 0)
    d, a, alpha = [], [], []
    for b in (*_BODIES[1:], None):
        if b is None:
            pos, quat = m.site("flange").pos, np.array([1.0, 0.0, 0.0, 0.0])
        else:
            pos, quat = m.body(b).pos, m.body(b).quat
        if abs(pos[1]) > 1e-12 or np.any(np.abs(quat[2:]) > 1e-12):
            raise RobotDescriptionError(f"{path}: {b or 'flange'} is not a DH offset")
        a.append(pos[0])
        d.append(pos[2])
        alpha.append(2.0 * np.arctan2(quat[1], quat[0]))
    return ArmDescription(
        joint_names=tuple(names),
        q_min=_ro(q_min),
        q_max=_ro(q_max),
        vmax=_ro(vmax),
        effort=_ro(effort),
        dh_d=_ro(d),
        dh_a=_ro(a),
        dh_alpha=_ro(alpha),
        source=str(path),
    )


@functools.cache
def ur12e() -> ArmDescription:
    """The project's UR12e (read once per process)."""
    return read_description(UR12E_XML)
