"""The SubnetIK network (joint-decoupled SubnetMLP): a shared backbone, six joint subnets.

Input (B, 15): the 9D pose of the flange in the DH base frame (rotation columns 1 and 2,
translation) and q_cur (6). A fixed, parameter-free step uses the exact symmetry of the arm
about the base z axis: the pose is rotated by -phi, phi the azimuth of the wrist centre
p05 = p - d6 * z, so the network sees a canonical pose (wrist centre in the x-z half
plane) and q_cur with q1 - phi; phi is added back to its q1 output. The wrist centre is
also given as a feature. Outputs per pose: for each joint i a subnet gives 8 hypotheses as
unnormalised (cos, sin) pairs, a reachability logit and 8 per-hypothesis validity logits.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from planner.kinematics.fk import DH_D

N_BRANCH = 8


@dataclass(frozen=True)
class SubnetConfig:
    width: int = 512  #: backbone width
    depth: int = 3  #: backbone hidden layers
    sub_width: int = 256  #: width of each joint subnet
    sub_depth: int = 2  #: hidden layers per joint subnet
    pos_scale: float = 1.0  #: [m] translations are divided by this

    def to_dict(self) -> dict:
        return asdict(self)


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.SiLU())
    return nn.Sequential(*layers)


class SubnetMLP(nn.Module):
    """SubnetMLP.

    forward(x9 (B, 9), q_cur (B, 6)) -> (cs (B, 8, 6, 2), valid_logit (B, 8), reach_logit (B,))
    """

    def __init__(self, cfg: SubnetConfig = SubnetConfig()):
        super().__init__()
        self.cfg = cfg
        n_in = 9 + 3 + 6
        self.backbone = nn.Sequential(_mlp([n_in] + [cfg.width] * cfg.depth), nn.SiLU())
        self.subnets = nn.ModuleList(
            _mlp([cfg.width + n_in] + [cfg.sub_width] * cfg.sub_depth + [2 * N_BRANCH])
            for _ in range(6)
        )
        self.valid_head = nn.Linear(cfg.width, N_BRANCH)
        self.reach_head = nn.Linear(cfg.width, 1)

    @staticmethod
    def azimuth(x9: torch.Tensor):
        """(cos phi, sin phi) (B,) of the wrist-centre azimuth; finite on the base axis."""
        z = torch.linalg.cross(x9[..., 0:3], x9[..., 3:6], dim=-1)
        wc = x9[..., 6:9] - float(DH_D[5]) * z
        r = torch.sqrt(wc[..., 0] ** 2 + wc[..., 1] ** 2 + 1e-12)
        return wc[..., 0] / r, wc[..., 1] / r

    def features(self, x9: torch.Tensor, q_cur: torch.Tensor, c, s) -> torch.Tensor:
        """Canonical features (B, 18): pose rotated by Rz(-phi), wrist centre, q_cur."""

        def rot(v):  # Rz(-phi) v
            return torch.stack(
                [c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1], v[..., 2]], dim=-1
            )

        r1, r2, p = rot(x9[..., 0:3]), rot(x9[..., 3:6]), rot(x9[..., 6:9])
        wc = p - float(DH_D[5]) * torch.linalg.cross(r1, r2, dim=-1)
        q1 = torch.atan2(
            torch.sin(q_cur[..., :1]) * c[..., None] - torch.cos(q_cur[..., :1]) * s[..., None],
            torch.cos(q_cur[..., :1]) * c[..., None] + torch.sin(q_cur[..., :1]) * s[..., None],
        )
        qc = torch.cat([q1, q_cur[..., 1:]], dim=-1)
        k = 1.0 / self.cfg.pos_scale
        return torch.cat([r1, r2, p * k, wc * k, qc / torch.pi], dim=-1)

    def forward(self, x9: torch.Tensor, q_cur: torch.Tensor):
        c, s = self.azimuth(x9)
        f = self.features(x9, q_cur, c, s)
        h = self.backbone(f)
        hf = torch.cat([h, f], dim=-1)
        cs = torch.stack([net(hf).reshape(-1, N_BRANCH, 2) for net in self.subnets], dim=2)
        # rotate the q1 (cos, sin) hypotheses back by +phi
        c1, s1 = cs[..., 0, 0], cs[..., 0, 1]
        cc, ss = c[:, None], s[:, None]
        q1 = torch.stack([c1 * cc - s1 * ss, s1 * cc + c1 * ss], dim=-1)
        cs = torch.cat([q1.unsqueeze(2), cs[:, :, 1:]], dim=2)
        return cs, self.valid_head(h), self.reach_head(h).squeeze(-1)
