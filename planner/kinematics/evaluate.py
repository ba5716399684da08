"""Evaluation helpers shared by training, tests and the benchmark: best-of-8 by FK."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from planner.kinematics.analytic import pose_residual_np
from planner.kinematics.fk import fk_dh_np

#: [m/rad] orientation weight when choosing the best hypothesis by FK pose error
SELECT_ROT_WEIGHT = 0.1


class BestOf(NamedTuple):
    q: np.ndarray  #: (B, 6) chosen joints
    index: np.ndarray  #: (B,) chosen hypothesis
    pos_err: np.ndarray  #: (B,) [m]
    rot_err: np.ndarray  #: (B,) [rad]


def best_by_fk(q: np.ndarray, T_base_flange: np.ndarray) -> BestOf:
    """Best hypothesis of q (B, K, 6) by FK pose error to T_base_flange (B, 4, 4)."""
    dp, dr = pose_residual_np(fk_dh_np(q), T_base_flange[:, None])
    j = np.argmin(dp + SELECT_ROT_WEIGHT * dr, axis=1)
    r = np.arange(len(q))
    return BestOf(q[r, j], j, dp[r, j], dr[r, j])


def oracle_metrics(ik, T_base_flange: np.ndarray, q_cur: np.ndarray, refine_steps: int = 0):
    """Succ@10mm [%] and mean orientation error [deg] of SubnetIK `ik` (best of 8 by FK)."""
    with torch.no_grad():
        res = ik.solve(
            torch.as_tensor(T_base_flange, dtype=torch.float32),
            torch.as_tensor(q_cur, dtype=torch.float32),
            refine_steps=refine_steps,
        )
    b = best_by_fk(res.q.double().numpy(), T_base_flange)
    return {
        "succ_10mm_pct": float(100 * np.mean(b.pos_err <= 0.01)),
        "orient_err_deg": float(np.degrees(b.rot_err.mean())),
        "pos_err_median_mm": float(1000 * np.median(b.pos_err)),
    }
