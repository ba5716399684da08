"""Joint ranges and the 2*pi-equivalent projection shared by analytic IK and SubnetIK."""

from __future__ import annotations

import numpy as np
import torch

from twin.cell import UR12E_Q_MAX, UR12E_Q_MIN

Q_MIN = UR12E_Q_MIN  #: (6,) [rad]
Q_MAX = UR12E_Q_MAX  #: (6,) [rad]
TWO_PI = 2.0 * np.pi


def wrap_np(x):
    """Angles wrapped to [-pi, pi)."""
    return np.remainder(np.asarray(x) + np.pi, TWO_PI) - np.pi


def wrap_torch(x: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to [-pi, pi); gradient 1 almost everywhere."""
    return torch.remainder(x + np.pi, TWO_PI) - np.pi


def nearest_in_range_np(theta, q_ref) -> np.ndarray:
    """Among the 2*pi-equivalents of theta (..., 6) within [Q_MIN, Q_MAX], the one nearest q_ref.

    q_ref broadcasts against theta (e.g. theta (B, 8, 6), q_ref (B, 1, 6)).
    """
    q = q_ref + wrap_np(theta - q_ref)
    q = q - TWO_PI * (q > Q_MAX) + TWO_PI * (q < Q_MIN)
    return q


def nearest_in_range_torch(theta: torch.Tensor, q_ref: torch.Tensor) -> torch.Tensor:
    """Torch version of nearest_in_range_np (differentiable in theta, gradient 1)."""
    lo = torch.as_tensor(Q_MIN, dtype=theta.dtype, device=theta.device)
    hi = torch.as_tensor(Q_MAX, dtype=theta.dtype, device=theta.device)
    q = q_ref + wrap_torch(theta - q_ref)
    shift = TWO_PI * ((q > hi).to(theta.dtype) - (q < lo).to(theta.dtype))
    return q - shift
