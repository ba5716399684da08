"""The cell config's optional `servo:` section: each joint's response to its reference.

The data type and its parser, apart from the emulation (twin/servo.py) so that the cell
config (twin/cell.py) can validate the section without importing the emulation, which
itself reads the cell config.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SERVO_MODELS = ("second_order", "first_order")


@dataclass(frozen=True)
class JointResponse:
    """Response of one joint to its reference: dead time, then a first- or second-order lag."""

    model: str  #: "second_order" or "first_order"
    delay_s: float  #: [s] dead time (fractional periods interpolate linearly)
    wn: float = 0.0  #: [rad/s] natural frequency (second_order)
    zeta: float = 0.0  #: damping ratio (second_order)
    tau: float = 0.0  #: [s] time constant (first_order)

    def discrete(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(Ad (2, 2), Bd (2,)): exact zero-order-hold step of the state [x, xd] over dt [s]."""
        if self.model == "second_order":
            A = np.array([[0.0, 1.0], [-(self.wn**2), -2.0 * self.zeta * self.wn]])
            B = np.array([0.0, self.wn**2])
            M = np.zeros((3, 3))
            M[:2, :2], M[:2, 2] = A * dt, B * dt
            E = _expm(M)
            return E[:2, :2], E[:2, 2]
        a = float(np.exp(-dt / self.tau))
        # x follows u with the time constant; xd is the mean velocity over the step
        return np.array([[a, 0.0], [-(1 - a) / dt, 0.0]]), np.array([1 - a, (1 - a) / dt])

    def as_dict(self) -> dict:
        d = {"model": self.model, "delay_s": round(float(self.delay_s), 6)}
        keys = ("wn", "zeta") if self.model == "second_order" else ("tau",)
        d.update({k: round(float(getattr(self, k)), 6) for k in keys})
        return d


def _expm(M: np.ndarray) -> np.ndarray:
    from scipy.linalg import expm

    return expm(M)


def parse_servo_section(raw, joint_names) -> dict[str, JointResponse]:
    """The `servo:` section (a mapping joint name -> response) -> {joint: JointResponse}.

    Raises ValueError with the field at fault (an unknown one too); an absent or null
    section gives {}.
    """
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ValueError("'servo' must be a mapping of joint names to responses")
    out = {}
    for name, r in raw.items():
        where = f"servo.{name}"
        if name not in joint_names:
            raise ValueError(f"'{where}': unknown joint (valid: {', '.join(joint_names)})")
        if not isinstance(r, dict):
            raise ValueError(f"'{where}' must be a mapping with model, delay_s and parameters")
        model = r.get("model")
        if model not in SERVO_MODELS:
            raise ValueError(f"'{where}.model' must be one of {SERVO_MODELS}, got {model!r}")
        keys = ("delay_s", "wn", "zeta") if model == "second_order" else ("delay_s", "tau")
        for k in r:
            if k not in ("model", *keys):
                raise ValueError(
                    f"unknown field '{where}.{k}' (valid for {model}: model, {', '.join(keys)})"
                )
        vals = {}
        for k in keys:
            v = r.get(k)
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
                raise ValueError(f"'{where}.{k}' must be a finite number, got {v!r}")
            vals[k] = float(v)
        if vals["delay_s"] < 0 or vals["delay_s"] > 0.5:
            raise ValueError(f"'{where}.delay_s' must be within [0, 0.5] s")
        if any(vals[k] <= 0 for k in keys if k != "delay_s"):
            raise ValueError(f"'{where}': wn, zeta and tau must be positive")
        out[name] = JointResponse(model=model, **vals)
    return out
