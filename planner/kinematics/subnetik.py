"""SubnetIK: learned, differentiable IK of the mounted UR12e with 8 branch hypotheses."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from link.resources import checkpoints
from planner.kinematics._validate import check_joints, check_poses
from planner.kinematics.limits import Q_MAX, Q_MIN, nearest_in_range_torch
from planner.kinematics.network import SubnetConfig, SubnetMLP
from planner.kinematics.pose import pose9d
from planner.kinematics.refine import fk_refine

DEFAULT_CHECKPOINT = checkpoints(__package__) / "subnetik.pt"  #: package data (link.resources)


class SubnetIKResult(NamedTuple):
    q: torch.Tensor  #: (B, 8, 6) [rad] hypothesis j follows analytic branch j, within ranges
    valid: torch.Tensor  #: (B, 8) probability that hypothesis j is an exact IK branch
    reach: torch.Tensor  #: (B,) probability that the pose is reachable


class SubnetIK:
    """Learned IK. Poses are grasp frames in the arm's DH base frame (T_base_grasp).

    T_flange_grasp (4, 4) is the grasp frame in the flange frame (the cell's gripper mount);
    the network itself works on flange poses T_base_flange = T_base_grasp @ T_flange_grasp^-1.
    """

    def __init__(self, net: SubnetMLP, T_flange_grasp=None, meta: dict | None = None):
        self.net = net.eval()
        Tfg = np.eye(4) if T_flange_grasp is None else np.asarray(T_flange_grasp, dtype=float)
        self._T_grasp_flange = torch.as_tensor(np.linalg.inv(Tfg))
        self.meta = meta or {}
        self._q_min = torch.as_tensor(Q_MIN)
        self._q_max = torch.as_tensor(Q_MAX)

    @classmethod
    def load(cls, path: str | Path = DEFAULT_CHECKPOINT, T_flange_grasp=None) -> SubnetIK:
        """Load a checkpoint written by planner.kinematics.train (T_flange_grasp: see class)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no SubnetIK checkpoint (run `make train-ik`)")
        ck = torch.load(path, map_location="cpu", weights_only=True)
        net = SubnetMLP(SubnetConfig(**ck["config"]))
        net.load_state_dict(ck["state_dict"])
        for prm in net.parameters():
            prm.requires_grad_(False)
        return cls(net, T_flange_grasp, ck.get("meta"))

    def to(self, dtype: torch.dtype) -> SubnetIK:
        """Cast the network (e.g. torch.float64 for finite-difference checks); returns self."""
        self.net = self.net.to(dtype)
        return self

    def solve(
        self,
        T_base_grasp: torch.Tensor,
        q_cur: torch.Tensor,
        refine_steps: int = 0,
        check: bool = True,
    ) -> SubnetIKResult:
        """IK hypotheses for grasp poses T_base_grasp (B, 4, 4) with current joints q_cur (B, 6).

        Differentiable w.r.t. T_base_grasp (gradients flow through q). Each angle is the
        2*pi-equivalent within the joint ranges nearest to q_cur. refine_steps > 0 adds
        damped Gauss-Newton steps through the FK (planner.kinematics.refine), also
        differentiable. check=False skips input validation (hot loops with trusted input).
        Computation is in the dtype of the network (float32 unless .to() was called).
        """
        if check:
            check_poses(T_base_grasp, "T_base_grasp")
            check_joints(q_cur, "q_cur", batch=T_base_grasp.shape[0], limits=(Q_MIN, Q_MAX))
        dtype = next(self.net.parameters()).dtype
        T = T_base_grasp.to(dtype) @ self._T_grasp_flange.to(dtype)
        q_ref = q_cur.to(dtype).unsqueeze(1)
        cs, valid_logit, reach_logit = self.net(pose9d(T), q_cur.to(dtype))
        theta = torch.atan2(cs[..., 1], cs[..., 0])  # (B, 8, 6)
        q = nearest_in_range_torch(theta, q_ref)
        if refine_steps > 0:
            q = fk_refine(q, T.unsqueeze(1), steps=refine_steps)
            q = nearest_in_range_torch(q, q_ref)
        return SubnetIKResult(
            q=q, valid=torch.sigmoid(valid_logit), reach=torch.sigmoid(reach_logit)
        )
