"""The project's one rotation and pose module: quaternions wxyz (MuJoCo's), rotations as
(3, 3) matrices, rotation vectors [rad] (axis x angle), poses as (4, 4) homogeneous
transforms. Conversions and products by MuJoCo's own functions (mju_mat2Quat,
mju_quat2Mat, mju_axisAngle2Quat, mju_mulQuat, mju_quat2Vel); the batch forms
(`rot_about`, `rot_between`) are vectorised numpy, tested against them. Rerun wants xyzw:
`xyzw()` converts at that boundary only."""

from __future__ import annotations

import mujoco
import numpy as np


def quat_to_mat(q_wxyz) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion wxyz (normalised first)."""
    q = np.asarray(q_wxyz, dtype=float)
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q / np.linalg.norm(q))
    return m.reshape(3, 3)


def mat_to_quat(R, positive_w: bool = False) -> np.ndarray:
    """Unit quaternion wxyz (4,) of a rotation matrix (3, 3) (or its 9 row-major values);
    positive_w: the one of q, -q with w >= 0."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return -q if positive_w and q[0] < 0 else q


def pose_to_T(pos, quat_wxyz) -> np.ndarray:
    """Homogeneous transform (4, 4) from a position (3,) and a quaternion wxyz (4,)."""
    T = np.eye(4)
    T[:3, :3] = quat_to_mat(quat_wxyz)
    T[:3, 3] = pos
    return T


def T_to_pose(T) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), quaternion wxyz (4,)) of a transform (4, 4)."""
    T = np.asarray(T, dtype=float)
    return T[:3, 3].copy(), mat_to_quat(T[:3, :3])


def xyzw(q_wxyz) -> np.ndarray:
    """wxyz -> xyzw, for Rerun (the only place the other order is used)."""
    q = np.asarray(q_wxyz, dtype=float)
    return q[..., [1, 2, 3, 0]]


def axis_angle_to_quat(axis, angle: float) -> np.ndarray:
    """Unit quaternion wxyz (4,) of a rotation by `angle` [rad] about `axis` (normalised)."""
    v = np.asarray(axis, dtype=float)
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, v / np.linalg.norm(v), float(angle))
    return q


def axis_angle_to_mat(axis, angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) by `angle` [rad] about `axis` (normalised)."""
    return quat_to_mat(axis_angle_to_quat(axis, angle))


def quat_mul(a, b) -> np.ndarray:
    """Product a * b (4,) of two quaternions wxyz: rotate by b, then by a."""
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return q


def quat_to_rotvec(q_wxyz) -> np.ndarray:
    """Rotation vector (3,) [rad] of a unit quaternion wxyz: axis x angle, angle in [0, pi]."""
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, np.asarray(q_wxyz, dtype=float), 1.0)
    return v


def rotvec(R) -> np.ndarray:
    """Rotation vector (3,) [rad] of a rotation matrix (3, 3)."""
    return quat_to_rotvec(mat_to_quat(R))


def rot_angle(R) -> float:
    """Rotation angle [rad] in [0, pi] of a rotation matrix (3, 3)."""
    return float(np.linalg.norm(rotvec(R)))


def pose_error(T: np.ndarray, T_ref: np.ndarray) -> tuple[float, float]:
    """(distance [m], rotation angle [deg]) of a pose (4, 4) from a reference pose."""
    e_pos = float(np.linalg.norm(T[:3, 3] - T_ref[:3, 3]))
    return e_pos, float(np.degrees(rot_angle(T_ref[:3, :3].T @ T[:3, :3])))


def rot_err(R_target, R) -> np.ndarray:
    """Rotation vector (3,) [rad] taking R to R_target, in the world frame."""
    return rotvec(np.asarray(R_target, dtype=float) @ np.asarray(R, dtype=float).T)


# Batch forms (numpy, vectorised: MuJoCo's functions take one rotation at a time; the tests
# check them against MuJoCo's per-element results).


def rot_about(axis, angles) -> np.ndarray:
    """Rotations (N, 3, 3) by angles (N,) [rad] about one unit axis (3,) (Rodrigues)."""
    d = np.asarray(axis, dtype=float)
    th = np.asarray(angles, dtype=float)
    K = np.array([[0, -d[2], d[1]], [d[2], 0, -d[0]], [-d[1], d[0], 0]])
    s, c = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def rot_between(a, b) -> np.ndarray:
    """Smallest rotations (N, 3, 3) taking unit vectors a (N, 3) onto unit vectors b (N, 3);
    opposite vectors get a half turn about an axis normal to a."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    v = np.cross(a, b)
    c = (a * b).sum(-1)
    s = np.linalg.norm(v, axis=-1)
    K = np.zeros((len(a), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K = K - K.transpose(0, 2, 1)
    f = np.where(s > 1e-9, (1 - c) / np.maximum(s, 1e-12) ** 2, 0.5)
    R = np.eye(3) + K + f[:, None, None] * K @ K
    opp = (s < 1e-9) & (c < 0)
    if opp.any():
        n = np.cross(a[opp], np.array([1.0, 0.0, 0.0]))
        small = np.linalg.norm(n, axis=1) < 1e-6
        n[small] = np.cross(a[opp], [0.0, 1.0, 0.0])[small]
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        R[opp] = 2 * n[:, :, None] * n[:, None, :] - np.eye(3)
    return R
