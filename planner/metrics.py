"""The metrics of docs/metrics.md section 1 computed from a plan (one definition for all users)."""

from __future__ import annotations

import numpy as np

from planner.kinematics import fk_np
from planner.plan import Plan
from twin.cell import CellConfig
from twin.gripper import gripper_geometry


def _travel(plan, arm, phases, plan_cell):
    dq, length, dur = 0.0, 0.0, 0.0
    for ph in phases:
        if arm not in ph.arms or not ph.is_motion:
            continue
        Q = ph.q[arm]
        dq += float(np.abs(np.diff(Q, axis=0)).sum())
        dur += ph.duration
        if plan_cell is not None:
            T = fk_np(Q, plan_cell.T_world_base(arm), plan_cell.T_flange_grasp)
            tcp = T[:, :3, 3] + gripper_geometry().tcp_z * T[:, :3, 2]
            length += float(np.linalg.norm(np.diff(tcp, axis=0), axis=1).sum())
    return dq, length, dur


def plan_metrics(plan: Plan, cell: CellConfig) -> dict:
    """traj_delta_rad, traj_len_m, dur_s (PK->HO of the holding arm + RG->PL of the receiving
    arm, along the planned paths) and the whole-sequence joint travel without home moves."""
    H, R = plan.roles["holding"], plan.roles["receiving"]
    i_pick = plan.phase_index("grip", "pick")
    i_ho_end = plan.phase_index("grip", "regrasp")
    i_rg = i_ho_end
    i_pl = plan.phase_index("release", "place")
    dq_h, len_h, dur_h = _travel(plan, H, plan.phases[i_pick:i_ho_end], cell)
    # the receiving arm from RG to PL: skip its approach to RG, start after the regrasp
    dq_r, len_r, dur_r = _travel(plan, R, plan.phases[i_rg:i_pl], cell)
    total = 0.0
    for ph in plan.phases:
        if not ph.is_motion:
            continue
        for a in ph.arms:
            home = cell.home(a)
            if np.allclose(ph.q[a][0], home, atol=1e-6) or np.allclose(
                ph.q[a][-1], home, atol=1e-6
            ):
                continue  # moves from and to home are excluded
            total += float(np.abs(np.diff(ph.q[a], axis=0)).sum())
    return {
        "traj_delta_rad": dq_h + dq_r,
        "traj_len_m": len_h + len_r,
        "dur_s": dur_h + dur_r,
        "traj_delta_all_rad": total,
        "plan_duration_s": plan.duration,
    }
