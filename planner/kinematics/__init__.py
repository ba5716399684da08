"""UR12e kinematics: FK (numpy / torch), analytic IK (8 branches) and SubnetIK (learned IK).

Frames: T_world_grasp = T_world_base @ FK_dh(q) @ T_flange_grasp (docs/frames.md section 3).
IK works in the arm's DH base frame: analytic IK on T_base_flange (or T_base_grasp through
AnalyticIK), SubnetIK on T_base_grasp. Joint order: shoulder_pan ... wrist_3, radians.
"""

from planner.kinematics.analytic import (
    BRANCH_SIGNS,
    AnalyticIK,
    AnalyticIKResult,
    ik_analytic,
    pose_residual_np,
)
from planner.kinematics.fk import fk_dh_np, fk_dh_torch, fk_np, fk_torch
from planner.kinematics.limits import Q_MAX, Q_MIN, nearest_in_range_np, nearest_in_range_torch
from planner.kinematics.pose import pose9d, pose_errors
from planner.kinematics.refine import fk_refine
from planner.kinematics.smooth import pair_cost, smooth_cost
from planner.kinematics.subnetik import DEFAULT_CHECKPOINT, SubnetIK, SubnetIKResult

__all__ = [
    "BRANCH_SIGNS",
    "DEFAULT_CHECKPOINT",
    "Q_MAX",
    "Q_MIN",
    "AnalyticIK",
    "AnalyticIKResult",
    "SubnetIK",
    "SubnetIKResult",
    "fk_dh_np",
    "fk_dh_torch",
    "fk_np",
    "fk_refine",
    "fk_torch",
    "ik_analytic",
    "nearest_in_range_np",
    "nearest_in_range_torch",
    "pair_cost",
    "pose9d",
    "pose_errors",
    "pose_residual_np",
    "smooth_cost",
]
