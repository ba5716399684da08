"""Grasp metrics: AUROC, coverage (2 cm / 20 deg with the finger-swap symmetry)."""

from __future__ import annotations

import numpy as np


def auroc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney, ties counted half); nan if one class only."""
    score = np.asarray(score, float)
    label = np.asarray(label, bool)
    n1, n0 = int(label.sum()), int((~label).sum())
    if n1 == 0 or n0 == 0:
        return float("nan")
    order = np.argsort(score, kind="mergesort")
    s = score[order]
    ranks = np.empty(len(s))
    i = 0
    while i < len(s):
        j = i
        while j + 1 < len(s) and s[j + 1] == s[i]:
            j += 1
        ranks[i : j + 1] = (i + j) / 2 + 1
        i = j + 1
    r = np.empty(len(s))
    r[order] = ranks
    return float((r[label].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def grasp_distance(
    Ta: np.ndarray, Tb: np.ndarray, at: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Pairwise translation [m] and rotation [deg] distances, Ta (A,4,4), Tb (B,4,4) -> (A,B).

    The rotation distance is the smaller of R_a^T R_b and R_a^T R_b Rz(pi) (parallel-jaw
    symmetry). Translation is between the points `at` [m] along each grasp's +z (approach)
    axis: 0 = grasp-frame origins (gripper base), tcp_z = the TCP between the pads.
    """
    pa = Ta[:, :3, 3] + at * Ta[:, :3, 2]
    pb = Tb[:, :3, 3] + at * Tb[:, :3, 2]
    dt = np.linalg.norm(pa[:, None] - pb[None], axis=-1)
    M = np.einsum("aji,bjk->abik", Ta[:, :3, :3], Tb[:, :3, :3])  # R_a^T R_b
    tr = np.trace(M, axis1=2, axis2=3)
    tr_flip = -M[..., 0, 0] - M[..., 1, 1] + M[..., 2, 2]
    c = np.clip((np.maximum(tr, tr_flip) - 1) / 2, -1, 1)
    return dt, np.degrees(np.arccos(c))


def coverage(
    T_ref: np.ndarray,
    T_sampled: np.ndarray,
    max_m: float = 0.02,
    max_deg: float = 20.0,
    at: float = 0.0,
) -> float:
    """Fraction of reference grasps with a sampled grasp within max_m and max_deg (translation
    measured at the point `at` along the approach axis, see grasp_distance)."""
    if len(T_ref) == 0:
        return float("nan")
    covered = np.zeros(len(T_ref), bool)
    for i in range(0, len(T_ref), 256):
        dt, da = grasp_distance(T_ref[i : i + 256], T_sampled, at)
        covered[i : i + 256] = ((dt <= max_m) & (da <= max_deg)).any(1)
    return float(covered.mean())
