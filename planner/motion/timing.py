"""Time-parameterisation of joint paths with TOPP-RA, sampled at 500 Hz and verified.

TOPP-RA enforces its limits only at gridpoints, and its spline deviates from the
piecewise-linear waypoints (NOTES-ecosystem 6): the samples are checked against the limits
afterwards, and the limits are tightened and the path re-timed when a sample exceeds them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import toppra as ta
import toppra.algorithm as algo
import toppra.constraint as constraint

from planner.plan import SAMPLE_DT

ta.setup_logging("WARNING")


class TimingError(RuntimeError):
    """The path could not be time-parameterised within the limits."""


@dataclass(frozen=True)
class Trajectory:
    t: np.ndarray  #: (T,) [s] from 0, step SAMPLE_DT, last sample at the end
    q: np.ndarray  #: (T, n) [rad]
    qd: np.ndarray  #: (T, n) [rad/s]
    qdd: np.ndarray  #: (T, n) [rad/s^2]

    @property
    def duration(self) -> float:
        return float(self.t[-1])


def dedupe(W: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Drop consecutive duplicate waypoints (TOPP-RA needs strictly increasing path length)."""
    W = np.asarray(W, float)
    keep = [0]
    for i in range(1, len(W)):
        if np.abs(W[i] - W[keep[-1]]).max() > tol:
            keep.append(i)
    return W[keep]


def _sample(traj, duration: float, dt: float):
    n = max(2, int(np.ceil(duration / dt - 1e-9)) + 1)
    t = np.minimum(np.arange(n) * dt, duration)
    t[-1] = duration
    return t, traj(t), traj(t, 1), traj(t, 2)


def time_path(
    W: np.ndarray,
    vmax: np.ndarray,
    amax: np.ndarray,
    dt: float = SAMPLE_DT,
    gridpoints: int = 400,
    max_tries: int = 6,
) -> Trajectory:
    """Time-optimal trajectory through waypoints W (N, n) under |qd| <= vmax, |qdd| <= amax.

    Starts and ends at rest. A single waypoint (or only duplicates) gives a zero-length
    trajectory holding that configuration.
    """
    W = dedupe(W)
    vmax, amax = np.asarray(vmax, float), np.asarray(amax, float)
    if len(W) == 1:
        z = np.zeros((1, W.shape[1]))
        return Trajectory(np.zeros(1), W.copy(), z, z.copy())
    seg = np.linalg.norm(np.diff(W, axis=0), axis=1)
    ss = np.concatenate([[0.0], np.cumsum(seg)])
    ss /= ss[-1]
    if len(W) == 2:  # a straight line: linear interpolation is exact
        path = ta.SplineInterpolator(ss, W, bc_type="natural")
    else:
        path = ta.SplineInterpolator(ss, W, bc_type="clamped")
    scale = 1.0
    for _ in range(max_tries):
        cons = [
            constraint.JointVelocityConstraint(np.c_[-vmax * scale, vmax * scale]),
            constraint.JointAccelerationConstraint(np.c_[-amax * scale, amax * scale]),
        ]
        inst = algo.TOPPRA(
            cons,
            path,
            parametrizer="ParametrizeConstAccel",
            gridpoints=np.linspace(0, 1, gridpoints),
        )
        traj = inst.compute_trajectory(0, 0)
        if traj is None:
            raise TimingError("TOPP-RA found no feasible parameterisation")
        t, q, qd, qdd = _sample(traj, traj.duration, dt)
        # finite differences of the samples are what a servo sees
        qd_fd = np.gradient(q, t, axis=0)
        v_ratio = np.max(np.abs(qd) / vmax)
        a_ratio = np.max(np.abs(np.gradient(qd_fd, t, axis=0)[1:-1]) / amax)
        if v_ratio <= 1.0 + 1e-6 and a_ratio <= 1.05:
            qd[0] = 0.0
            qd[-1] = 0.0
            q[0], q[-1] = W[0], W[-1]
            return Trajectory(t, q, qd, qdd)
        scale *= 0.97 / max(v_ratio, a_ratio / 1.05, 1.0)
    raise TimingError(f"samples exceed the limits after {max_tries} re-timings")
