"""Joint servo emulation: what the UR controller does to a position setpoint at 500 Hz.

A setpoint reachable within a few periods (3) at the velocity limit is applied directly (with
its velocity feed-forward), as servoJ does for a streamed trajectory, late packets included.
A farther setpoint (a step) is approached on a velocity- and acceleration-limited profile
that stops at the target, so the joint never exceeds its velocity limit.

Optionally (the cell config's `servo:` section, see ServoResponse below) the reference then
goes through a per-joint dead time and first- or second-order lag, like a real controller's.
"""

from __future__ import annotations

import numpy as np

from twin.servo_section import (  # noqa: F401 (re-exported)
    SERVO_MODELS,
    JointResponse,
    parse_servo_section,
)

_FROM_CELL = object()  #: JointServo(response=...) default: the default cell config's section


class JointServo:
    """Per-arm reference generator. Shapes (6,); units rad, rad/s, rad/s^2, s."""

    def __init__(
        self,
        q0: np.ndarray,
        vmax: np.ndarray,
        amax: np.ndarray,
        dt: float,
        direct_periods=3,
        response=_FROM_CELL,
    ):
        """response: a ServoResponse, None (the reference goes to the joints directly), or by
        default the `servo:` section of the default cell config (BICELL_CELL or
        mjcf/cell/cell.yaml; none there: directly)."""
        self.q_ref = np.array(q0, dtype=float)
        self.qd_ref = np.zeros_like(self.q_ref)
        self.q_cmd = self.q_ref.copy()
        self.qd_cmd = np.zeros_like(self.q_ref)
        self.vmax, self.amax, self.dt = np.asarray(vmax), np.asarray(amax), dt
        self.direct_periods = direct_periods
        self.response = default_response(dt) if response is _FROM_CELL else response
        if self.response is not None:
            self.response.reset(self.q_ref)

    def reset(self, q: np.ndarray) -> None:
        self.q_ref[:] = q
        self.q_cmd[:] = q
        self.qd_ref[:] = 0.0
        self.qd_cmd[:] = 0.0
        if self.response is not None:
            self.response.reset(self.q_ref)

    def command(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        self.q_cmd[:] = q
        self.qd_cmd[:] = 0.0 if qd is None else np.clip(qd, -self.vmax, self.vmax)

    def update(self) -> tuple[np.ndarray, np.ndarray]:
        """Advance one period; returns the (q_ref, qd_ref) to apply (after the response)."""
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
        if self.response is not None:
            return self.response.update(self.q_ref, self.qd_ref)
        return self.q_ref, self.qd_ref


# --- the servo response (the cell config's optional `servo:` section) ------------------------
#
# A real controller does not put a streamed setpoint on the joint at once: the joint follows
# it after a dead time and with a second-order (or first-order) lag. The cell config can
# carry that response per joint (calibration writes it, `python -m calibration servo`):
#
#   servo:
#     shoulder_pan: {model: second_order, delay_s: 0.008, wn: 40.0, zeta: 0.9}
#     wrist_3: {model: first_order, delay_s: 0.004, tau: 0.02}
#
# A joint not listed (and a config with no `servo:` section, today's default) follows the
# reference directly, exactly as before. The section describes the whole commanded-to-
# measured response; the physics step after each reference update adds one period of dead
# time of its own, so the emulation delays by delay_s - PHYSICS_PERIODS periods. The same
# model, discretised the same way, is what the identification fits (calibration.servo_fit):
# a fit of the twin's own run recovers the section within a few % (the physics' own lag
# remains, docs/calibration.md).

PHYSICS_PERIODS = 1  #: dead time [periods] the twin's physics adds to the emulated response


class ServoResponse:
    """The configured response of one arm's six joints, stepped once per period.

    Joints without a response (None) pass the reference through unchanged.
    """

    def __init__(self, joints: list[JointResponse | None], dt: float):
        self.joints, self.dt = list(joints), dt
        self.active = np.array([j is not None for j in self.joints])
        n = len(self.joints)
        self.Ad = np.zeros((n, 2, 2))
        self.Bd = np.zeros((n, 2))
        self.d_int = np.zeros(n, dtype=int)
        self.d_frac = np.zeros(n)
        for i, j in enumerate(self.joints):
            if j is None:
                continue
            self.Ad[i], self.Bd[i] = j.discrete(dt)
            # the physics step after each reference update adds one period of its own
            # (the state is read after it), so the emulated dead time is one period less
            d = max(0.0, j.delay_s / dt - PHYSICS_PERIODS)
            self.d_int[i], self.d_frac[i] = int(np.floor(d)), d - np.floor(d)
        self.buf = np.zeros((int(self.d_int.max()) + 2, n))  # ring of past references
        self.head = 0
        self.x = np.zeros((n, 2))

    def reset(self, q: np.ndarray) -> None:
        self.buf[:] = q
        self.x[:, 0], self.x[:, 1] = q, 0.0

    def delayed(self) -> np.ndarray:
        """The reference delay_s ago (linear interpolation between periods)."""
        L, cols = len(self.buf), np.arange(len(self.joints))
        a = self.buf[(self.head - self.d_int) % L, cols]
        b = self.buf[(self.head - self.d_int - 1) % L, cols]
        return (1 - self.d_frac) * a + self.d_frac * b

    def update(self, q_ref: np.ndarray, qd_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Feed this period's reference; returns the (q, qd) the joint controllers get."""
        self.head = (self.head + 1) % len(self.buf)
        self.buf[self.head] = q_ref
        u = self.delayed()
        self.x = np.einsum("nij,nj->ni", self.Ad, self.x) + self.Bd * u[:, None]
        q = np.where(self.active, self.x[:, 0], q_ref)
        qd = np.where(self.active, self.x[:, 1], qd_ref)
        return q, qd


def response_from_cell(cell, dt: float) -> ServoResponse | None:
    """The cell config's servo response for one arm (None: no `servo:` section)."""
    from twin.cell import JOINT_NAMES

    joints = cell.servo
    if not joints:
        return None
    return ServoResponse([joints.get(n) for n in JOINT_NAMES], dt)


def default_response(dt: float) -> ServoResponse | None:
    """The servo response of the default cell config (BICELL_CELL or mjcf/cell/cell.yaml)."""
    from twin.cell import load_cell

    return response_from_cell(load_cell(), dt)
