"""What a grip can hold: the pads' friction against the load a held object puts on them.

`GripModel` (the squeeze and friction of the pads, the twin's figures) is shared by the
selection's grip margins (planner.selection.stability, worst cases over a transport) and by
motion's held-object limit (planner.motion.held, the load at each 2 ms sample of a timed
segment). Both read the same two capacities of one grasp:

- sliding: 2 mu F, the two pads' friction, against the force the pads must apply in their
  plane (across the closing axis);
- torsion about the closing axis: per pad the torsional friction (MuJoCo's condim 4
  coefficient, a length) and the sliding friction over the contact patch's lever (the mean
  distance of the pad's touching lines from their centroid, planner.grasp.labels), i.e.
  2 F (mu_torsion + mu lever), against the moment about that axis through the patches'
  centre.

`held_load` is the load of a held object moving with its gripper: from the grasp frame's
poses at the samples (forward kinematics of the timed joints), the object's centre of mass
acceleration a and its angular velocity and acceleration (finite differences, what the servo
and the object see), the force the pads apply is f = m (a - g) and the moment about the
patches' centre tau = I alpha + omega x I omega + (c_com - c_patch) x f.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY = 9.81  #: [m/s^2]
G_VEC = np.array([0.0, 0.0, -GRAVITY])


@dataclass(frozen=True)
class GripModel:
    """The squeeze and friction of the gripper's pads."""

    force_n: float  #: [N] normal force of each pad on the object (the actuator's limit)
    mu: float  #: sliding friction of the pads (their geoms take priority over the object's)
    mu_torsion: float  #: [m] torsional friction of the pads (MuJoCo condim 4)
    #: [m/s^2] inertial load on top of gravity: the tool's acceleration in the planned
    #: moves (the default motion's joint accelerations at the arm's reach give 2-4 m/s^2)
    accel: float = 3.0

    @classmethod
    def from_gripper(cls, accel: float = 3.0) -> GripModel:
        """The twin's gripper model (mjcf/gripper/gripper.xml)."""
        import mujoco

        from twin.gripper import GRIPPER_XML, gripper_geometry

        m = mujoco.MjModel.from_xml_path(str(GRIPPER_XML))
        fr = m.geom("pad_right").friction
        return cls(gripper_geometry().max_force, float(fr[0]), float(fr[1]), accel)

    @property
    def sliding_capacity(self) -> float:
        """[N] the two pads' sliding friction."""
        return 2.0 * self.mu * self.force_n

    def torsion_capacity(self, lever: float) -> float:
        """[N m] the two pads' friction moment about the closing axis (patch lever [m])."""
        return 2.0 * self.force_n * (self.mu_torsion + self.mu * lever)


@dataclass(frozen=True)
class HeldObject:
    """A held object's inertia and where the pads hold it, in its grasp's frame."""

    mass: float  #: [kg]
    com: np.ndarray  #: (3,) [m] centre of mass, grasp frame
    inertia: np.ndarray  #: (3, 3) [kg m^2] about the centre of mass, grasp frame
    patch: np.ndarray  #: (3,) [m] centre of the pads' contact patches, grasp frame
    lever: float  #: [m] the patches' lever (planner.grasp.labels)

    @classmethod
    def of(cls, mass, com_obj, inertia_obj, T_grasp_object, patch, lever) -> HeldObject:
        """From the object-frame centre of mass and inertia and the grasp's T_grasp_object."""
        R, t = T_grasp_object[:3, :3], T_grasp_object[:3, 3]
        return cls(float(mass), R @ np.asarray(com_obj, float) + t,
                   R @ np.asarray(inertia_obj, float) @ R.T, np.asarray(patch, float),
                   float(lever))  # fmt: skip


def _rotvec(R: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors of rotation matrices (N, 3, 3) (small angles exact enough)."""
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(c)
    w = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
    s = np.where(th > 1e-9, th / np.maximum(2.0 * np.sin(th), 1e-12), 0.5)
    return w * s[:, None]


def held_load(T_wg: np.ndarray, dt: float, obj: HeldObject, grip: GripModel) -> dict:
    """The grip's load at each sample of a held object moving with its grasp frame T_wg
    (N, 4, 4) sampled every dt [s] (at rest before and after: the first and last sample's
    accelerations are those of a stop). -> per sample (N,): `sliding` (the in-plane force
    over 2 mu F), `torsion` (the moment about the closing axis over its capacity), `use`
    (their sum: the two share the pads' friction; 1 is at the edge of slipping), and
    `accel` [m/s^2], `alpha` [rad/s^2] the centre of mass's linear and the angular
    acceleration."""
    T = np.asarray(T_wg, float)
    R = T[:, :3, :3]
    p = np.einsum("nij,j->ni", R, obj.com) + T[:, :3, 3]
    pp = np.vstack([p[:1], p, p[-1:]])  # at rest before and after
    a = (pp[2:] - 2 * pp[1:-1] + pp[:-2]) / dt**2
    # angular velocity between samples (world frame), then at and between them
    RR = np.concatenate([R[:1], R, R[-1:]])
    dR = np.einsum("nji,njk->nik", RR[:-1], RR[1:])  # R_k^T R_{k+1}
    w_mid = np.einsum("nij,nj->ni", RR[:-1], _rotvec(dR)) / dt  # (n + 1, 3)
    w = 0.5 * (w_mid[:-1] + w_mid[1:])
    alpha = (w_mid[1:] - w_mid[:-1]) / dt
    f = obj.mass * (a - G_VEC)  # what the pads apply to the object [N]
    f_g = np.einsum("nji,nj->ni", R, f)  # in the grasp frame
    sliding = np.linalg.norm(f_g[:, 1:], axis=1) / grip.sliding_capacity
    w_g = np.einsum("nji,nj->ni", R, w)
    al_g = np.einsum("nji,nj->ni", R, alpha)
    Iw = np.einsum("ij,nj->ni", obj.inertia, w_g)
    tau = (np.einsum("ij,nj->ni", obj.inertia, al_g) + np.cross(w_g, Iw)
           + np.cross(obj.com - obj.patch, f_g))  # fmt: skip
    torsion = np.abs(tau[:, 0]) / grip.torsion_capacity(obj.lever)
    return {"sliding": sliding, "torsion": torsion, "use": sliding + torsion,
            "accel": np.linalg.norm(a, axis=1),
            "alpha": np.linalg.norm(alpha, axis=1)}  # fmt: skip
