"""Joint servo emulation: what the UR controller does to a position setpoint at 500 Hz.

A setpoint reachable within a few periods (3) at the velocity limit is applied directly (with
its velocity feed-forward), as servoJ does for a streamed trajectory, late packets included.
A farther setpoint (a step) is approached on a velocity- and acceleration-limited profile
that stops at the target, so the joint never exceeds its velocity limit.
"""

from __future__ import annotations

import numpy as np


class JointServo:
    """Per-arm reference generator. Shapes (6,); units rad, rad/s, rad/s^2, s."""

    def __init__(
        self, q0: np.ndarray, vmax: np.ndarray, amax: np.ndarray, dt: float, direct_periods=3
    ):
        self.q_ref = np.array(q0, dtype=float)
        self.qd_ref = np.zeros_like(self.q_ref)
        self.q_cmd = self.q_ref.copy()
        self.qd_cmd = np.zeros_like(self.q_ref)
        self.vmax, self.amax, self.dt = np.asarray(vmax), np.asarray(amax), dt
        self.direct_periods = direct_periods

    def reset(self, q: np.ndarray) -> None:
        self.q_ref[:] = q
        self.q_cmd[:] = q
        self.qd_ref[:] = 0.0
        self.qd_cmd[:] = 0.0

    def command(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        self.q_cmd[:] = q
        self.qd_cmd[:] = 0.0 if qd is None else np.clip(qd, -self.vmax, self.vmax)

    def update(self) -> tuple[np.ndarray, np.ndarray]:
        """Advance one period; returns the (q_ref, qd_ref) to apply."""
        e = self.q_cmd - self.q_ref
        # a streamed setpoint that arrives a period or two late (network jitter) is still
        # followed directly; only a real jump goes through the limited profile
        direct = np.abs(e) <= self.vmax * self.dt * self.direct_periods
        # limited profile: the fastest velocity from which we can still stop at the target
        v_stop = np.sign(e) * np.minimum(self.vmax, np.sqrt(2 * self.amax * np.abs(e)))
        dv = np.clip(v_stop - self.qd_ref, -self.amax * self.dt, self.amax * self.dt)
        v = np.clip(self.qd_ref + dv, -self.vmax, self.vmax)
        step = v * self.dt
        overshoot = np.abs(step) >= np.abs(e)
        q_new = np.where(overshoot, self.q_cmd, self.q_ref + step)
        v = np.where(overshoot, 0.0, v)
        self.q_ref = np.where(direct, self.q_cmd, q_new)
        self.qd_ref = np.where(direct, self.qd_cmd, v)
        return self.q_ref, self.qd_ref
