"""Rigid transforms as (R (3, 3), t (3,)) and their conversions for the cell config, in the
units calibration reports (degrees); the rotations themselves are twin.poses'."""

from __future__ import annotations

import numpy as np

from twin.poses import mat_to_quat, rot_angle, rotvec


def to_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (4,) wxyz of a rotation matrix, w >= 0."""
    return mat_to_quat(R, positive_w=True)


def rot_deg(R: np.ndarray) -> float:
    """Rotation angle [deg] of R."""
    return float(np.degrees(rot_angle(R)))


def rotvec_deg(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) [deg] of R."""
    return np.degrees(rotvec(R))
