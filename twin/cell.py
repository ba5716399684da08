"""The cell config (mjcf/cell/cell.yaml): base poses, home, gripper mount, handover region.

The single source that the twin and the planner read (docs/files.md section 1).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from link.resources import DEFAULT_CELL, resource_path
from link.robot import ur12e
from twin.poses import pose_to_T

CELL_ENV = "BICELL_CELL"  #: environment variable: the cell config to use instead of DEFAULT_CELL
ARMS = ("left", "right")
#: The UR12e description (UR10e kinematics, UR's published DH table and limits), read from
#: mjcf/ur12e/ur12e.xml by link.robot: these names hold that one source's numbers (plain
#: arrays: torch and others warn on read-only ones).
_UR12E = ur12e()
JOINT_NAMES = _UR12E.joint_names
UR12E_DH_D = _UR12E.dh_d.copy()  #: (6,) [m]
UR12E_DH_A = _UR12E.dh_a.copy()  #: (6,) [m]
UR12E_DH_ALPHA = _UR12E.dh_alpha.copy()  #: (6,) [rad]
UR12E_Q_MIN = _UR12E.q_min.copy()  #: (6,) [rad]
UR12E_Q_MAX = _UR12E.q_max.copy()  #: (6,) [rad]
UR12E_VMAX = _UR12E.vmax.copy()  #: (6,) [rad/s] 120, 120, 180, 180, 180, 180 deg/s
UR12E_EFFORT = _UR12E.effort.copy()  #: (6,) [N m]


class CellConfigError(ValueError):
    """The cell config file is missing a field or holds an invalid value."""


@dataclass(frozen=True)
class CellDefaults:
    """The optional fields of the cell config and their values when absent (the one place)."""

    flange_grasp_pos: tuple = (0.0, 0.0, 0.0)  #: gripper.flange_grasp_pos [m]
    flange_grasp_quat: tuple = (1.0, 0.0, 0.0, 0.0)  #: gripper.flange_grasp_quat wxyz
    handover_c_min: float = 0.5  #: handover.c_min
    speed_scale: float = 0.5  #: planning.speed_scale
    accel_limits: tuple = (2.5,) * 6  #: planning.accel_limits [rad/s^2]
    cartesian_speed: float = 0.1  #: planning.cartesian_speed [m/s]
    jerk_limits: tuple = (25.0,) * 6  #: planning.jerk_limits [rad/s^3]
    velocity_margin: float = 0.05  #: planning.velocity_margin


DEFAULTS = CellDefaults()


@dataclass(frozen=True)
class ArmConfig:
    name: str
    base_pos: np.ndarray  #: (3,) [m] world position of the DH base frame
    base_quat: np.ndarray  #: (4,) wxyz world orientation of the DH base frame
    home: np.ndarray  #: (6,) [rad] home joint configuration

    @property
    def T_world_base(self) -> np.ndarray:
        return pose_to_T(self.base_pos, self.base_quat)


@dataclass(frozen=True)
class CellConfig:
    path: Path
    arms: dict[str, ArmConfig]
    table_center_xy: np.ndarray  #: (2,) [m]
    table_size_xy: np.ndarray  #: (2,) [m]
    table_thickness: float  #: [m]
    gripper_model: Path
    T_flange_grasp: np.ndarray  #: (4, 4) grasp frame in the flange (tool0) frame
    holding_arm: str
    receiving_arm: str
    handover_center: np.ndarray  #: (3,) [m] world
    handover_half_size: np.ndarray  #: (3,) [m]
    handover_direction: np.ndarray  #: (3,) unit, world
    handover_c_min: float
    speed_scale: float
    accel_limits: np.ndarray  #: (6,) [rad/s^2]
    cartesian_speed: float  #: [m/s]
    raw: dict = field(repr=False, default_factory=dict)
    #: joint name -> twin.servo_section.JointResponse (the `servo:` section; {}: follow directly)
    servo: dict = field(default_factory=dict)
    #: (6,) [rad/s^3] per-joint jerk bound of planned motions (planning.jerk_limits)
    jerk_limits: np.ndarray = field(default_factory=lambda: np.array(DEFAULTS.jerk_limits))
    #: fraction of the published velocity limits kept free against rounding and tracking
    #: (planning.velocity_margin): the planner's full speed is (1 - margin) x published
    velocity_margin: float = DEFAULTS.velocity_margin

    def T_world_base(self, arm: str) -> np.ndarray:
        return self.arms[arm].T_world_base

    def home(self, arm: str) -> np.ndarray:
        return self.arms[arm].home.copy()


def _get(d: dict, key: str, path: Path, where: str = ""):
    if not isinstance(d, dict) or key not in d:
        raise CellConfigError(f"{path}: missing field '{where}{key}'")
    return d[key]


def _vec(v, n: int, path: Path, where: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise CellConfigError(f"{path}: field '{where}' must be {n} finite numbers, got {v!r}")
    return a


def _positive(a: np.ndarray, path: Path, where: str) -> np.ndarray:
    if np.any(a <= 0):
        raise CellConfigError(f"{path}: field '{where}' must be positive, got {a.tolist()}")
    return a


def _margin(v, path: Path) -> float:
    try:
        m = float(v)
    except (TypeError, ValueError):
        m = float("nan")
    if not 0.0 <= m < 0.5:
        raise CellConfigError(
            f"{path}: field 'planning.velocity_margin' must be in [0, 0.5), got {v!r}"
        )
    return m


def default_cell_path() -> Path:
    """The cell config in use: $BICELL_CELL when set, else mjcf/cell/cell.yaml."""
    env = os.environ.get(CELL_ENV)
    return Path(env) if env else DEFAULT_CELL


def _servo(raw: dict, path: Path) -> dict:
    from twin.servo_section import parse_servo_section

    try:
        return parse_servo_section(raw.get("servo"), JOINT_NAMES)
    except ValueError as e:
        raise CellConfigError(f"{path}: {e}") from None


def load_cell(path: str | Path | None = None) -> CellConfig:
    """Read and validate the cell config (None: default_cell_path())."""
    path = default_cell_path() if path is None else Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise CellConfigError(f"{path}: file not found") from None
    except yaml.YAMLError as e:
        raise CellConfigError(f"{path}: invalid YAML ({str(e).splitlines()[0]})") from None
    arms = {}
    for name in ARMS:
        a = _get(_get(raw, "arms", path), name, path, "arms.")
        where = f"arms.{name}."
        home = _vec(_get(a, "home", path, where), 6, path, where + "home")
        if np.any(home < UR12E_Q_MIN) or np.any(home > UR12E_Q_MAX):
            raise CellConfigError(f"{path}: '{where}home' is outside the joint ranges")
        arms[name] = ArmConfig(
            name=name,
            base_pos=_vec(_get(a, "base_pos", path, where), 3, path, where + "base_pos"),
            base_quat=_vec(_get(a, "base_quat", path, where), 4, path, where + "base_quat"),
            home=home,
        )
    table = _get(raw, "table", path)
    grip = _get(raw, "gripper", path)
    roles = _get(raw, "roles", path)
    ho = _get(raw, "handover", path)
    plan = _get(raw, "planning", path)
    holding, receiving = roles.get("holding"), roles.get("receiving")
    if {holding, receiving} != set(ARMS):
        raise CellConfigError(f"{path}: roles must name 'left' and 'right' once each")
    d = ho.get("direction")
    if d is None:
        d = arms[receiving].base_pos - arms[holding].base_pos
        d[2] = 0.0
    d = _vec(d, 3, path, "handover.direction")
    if np.linalg.norm(d) < 1e-9:
        raise CellConfigError(f"{path}: handover direction is zero")
    model = resource_path(_get(grip, "model", path, "gripper."))
    return CellConfig(
        path=path,
        arms=arms,
        table_center_xy=_vec(_get(table, "center_xy", path, "table."), 2, path, "table.center_xy"),
        table_size_xy=_vec(_get(table, "size_xy", path, "table."), 2, path, "table.size_xy"),
        table_thickness=float(_get(table, "thickness", path, "table.")),
        gripper_model=model,
        T_flange_grasp=pose_to_T(
            _vec(
                grip.get("flange_grasp_pos", DEFAULTS.flange_grasp_pos),
                3,
                path,
                "gripper.flange_grasp_pos",
            ),
            _vec(
                grip.get("flange_grasp_quat", DEFAULTS.flange_grasp_quat),
                4,
                path,
                "gripper.flange_grasp_quat",
            ),
        ),
        holding_arm=holding,
        receiving_arm=receiving,
        handover_center=_vec(_get(ho, "center", path, "handover."), 3, path, "handover.center"),
        handover_half_size=_vec(
            _get(ho, "half_size", path, "handover."), 3, path, "handover.half_size"
        ),
        handover_direction=d / np.linalg.norm(d),
        handover_c_min=float(ho.get("c_min", DEFAULTS.handover_c_min)),
        speed_scale=float(plan.get("speed_scale", DEFAULTS.speed_scale)),
        accel_limits=_vec(
            plan.get("accel_limits", DEFAULTS.accel_limits), 6, path, "planning.accel_limits"
        ),
        cartesian_speed=float(plan.get("cartesian_speed", DEFAULTS.cartesian_speed)),
        raw=raw,
        servo=_servo(raw, path),
        jerk_limits=_positive(
            _vec(plan.get("jerk_limits", DEFAULTS.jerk_limits), 6, path, "planning.jerk_limits"),
            path,
            "planning.jerk_limits",
        ),
        velocity_margin=_margin(plan.get("velocity_margin", DEFAULTS.velocity_margin), path),
    )
