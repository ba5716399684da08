"""Differentiable planning energies of the method (paper section "Bimanual Planning EBMs").

Each term maps a batch of key-pose tuples to a cost per tuple (N,), in torch, so its
gradient steers the guided sampler. Weights default to the paper's cost-weight table.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple

import torch

from planner.kinematics import fk_dh_torch, pose_errors, smooth_cost
from planner.selection.context import SelectionContext

TERMS = (
    "smooth",
    "grasp_collision",
    "handover_region",
    "handover_orientation",
    "handover_collision",
    "regrasp",
)


@dataclass(frozen=True)
class EnergyWeights:
    """lambda_i of the paper's cost-weight table."""

    smooth_pkpl: float = 0.005  #: smoothness gradient into PK and PL
    smooth_ho: float = 0.01  #: smoothness gradient into HO
    grasp_collision: float = 0.025
    handover_region: float = 0.1
    handover_orientation: float = 0.3
    handover_collision: float = 1e-4
    regrasp: float = 0.001

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class EnergyParams:
    margin: float = 0.01  #: [m] delta of the collision penalty v = max(0, delta - d_min)
    softmin_tau: float = 0.004  #: [m] temperature of the soft-min over spheres
    d_safe: float = 0.03  #: [m] required gripper-gripper clearance at the regrasp
    ik_pos_tol: float = 0.02  #: [m] a SubnetIK hypothesis counts as valid below this FK error
    ik_rot_tol: float = 0.15  #: [rad]
    region_scale: float = 0.1  #: [m] the region penalty is ((excess) / scale)^2
    #: grasp collision also penalises the gripper (pads excepted) inside the object itself
    object_collision: bool = False


class KeyPoseBatch(NamedTuple):
    G_pk: torch.Tensor  #: (N, 4, 4) pick grasp, object frame
    G_pl: torch.Tensor  #: (N, 4, 4) place grasp, object frame
    pk: torch.Tensor  #: (N, 4, 4) world
    ho: torch.Tensor
    rg: torch.Tensor
    pl: torch.Tensor


def softmin(d: torch.Tensor, tau: float, dim: int = -1) -> torch.Tensor:
    return -tau * torch.logsumexp(-d / tau, dim=dim)


def sphere_centres(T: torch.Tensor, spheres: torch.Tensor) -> torch.Tensor:
    """World centres (N, K, 3) of grasp-frame spheres (K, 4) at poses T (N, 4, 4)."""
    return spheres[:, :3] @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3]


def scene_collision(ctx: SelectionContext, T: torch.Tensor, p: EnergyParams) -> torch.Tensor:
    """v^2 / delta^2 with v = max(0, delta - soft-min sphere clearance to P_scene); (N,)."""
    d = ctx.sdf(sphere_centres(T, ctx.spheres)) - ctx.spheres[:, 3]
    v = torch.relu(p.margin - softmin(d, p.softmin_tau))
    return v**2 / p.margin**2


def object_penetration(ctx: SelectionContext, G: torch.Tensor, p: EnergyParams) -> torch.Tensor:
    """v^2 / delta^2 with v = max(0, -soft-min signed clearance) of the gripper's non-pad
    spheres (and wrist) to the object's convex parts, grasps G (N, 4, 4) in the object frame;
    (N,). Only penetration costs (the pads are meant to touch, the rest just not go in)."""
    S = ctx.spheres_body
    c = sphere_centres(G, S)  # (N, K, 3) object frame
    r = S[:, 3].expand(c.shape[:2])
    # only spheres that reach into the object's bounding sphere can penetrate it
    near = (c.detach().norm(dim=-1) < ctx.object_radius + r).flatten()
    idx = near.nonzero().squeeze(1)
    cn = c.reshape(-1, 3)[idx]
    part_d = [
        (torch.einsum("mc,pfc->mpf", cn, A[..., :3]) - A[..., 3]).amax(-1)  # (M, P) per part
        for A in ctx.object_planes.values()
    ]
    # >= the distance outside a part, exact inside; the union: the nearest part
    dn = torch.cat(part_d, dim=1).amin(-1) - r.reshape(-1)[idx]
    d = torch.full_like(r.reshape(-1), 1.0).index_put((idx,), dn).reshape(r.shape)
    v = torch.relu(-softmin(d, p.softmin_tau))
    return v**2 / p.margin**2


def grasp_collision(ctx, b: KeyPoseBatch, p: EnergyParams) -> torch.Tensor:
    """Pick and place grippers against the scene (and, with p.object_collision, the object)."""
    e = scene_collision(ctx, b.pk, p) + scene_collision(ctx, b.pl, p)
    if p.object_collision:
        e = e + object_penetration(ctx, b.G_pk, p) + object_penetration(ctx, b.G_pl, p)
    return e


def handover_collision(ctx, b: KeyPoseBatch, p: EnergyParams) -> torch.Tensor:
    return scene_collision(ctx, b.ho, p)


def _tcp(ctx, T: torch.Tensor) -> torch.Tensor:
    return T[:, :3, 3] + ctx.tcp_z * T[:, :3, 2]


def handover_region(ctx, b: KeyPoseBatch, p: EnergyParams) -> torch.Tensor:
    """Soft box: squared excess of the handover TCP beyond the region, per axis."""
    excess = torch.relu((_tcp(ctx, b.ho) - ctx.ho_center).abs() - ctx.ho_half)
    return ((excess / p.region_scale) ** 2).sum(-1)


def handover_orientation(ctx, b: KeyPoseBatch, p: EnergyParams) -> torch.Tensor:
    """max(-d^T R e_z, 0) + max(c_min - |d^T R e_z|, 0): approach toward the receiving arm."""
    a = b.ho[:, :3, 2] @ ctx.ho_dir
    return torch.relu(-a) + torch.relu(ctx.c_min - a.abs())


def regrasp(ctx, b: KeyPoseBatch, p: EnergyParams) -> torch.Tensor:
    """((max(d_safe - d_min, 0)) / d_safe)^2, d_min between the PK and PL grippers placed on
    the object in one frame (soft-min of sphere surface distances)."""
    S = ctx.spheres_coarse
    ca, cb = sphere_centres(b.G_pk, S), sphere_centres(b.G_pl, S)  # (N, K, 3)
    d = torch.cdist(ca, cb) - (S[:, 3][:, None] + S[:, 3][None, :])
    d_min = softmin(d.flatten(1), p.softmin_tau)
    return (torch.relu(p.d_safe - d_min) / p.d_safe) ** 2


def smoothness(ctx, b: KeyPoseBatch, p: EnergyParams, ik) -> torch.Tensor:
    """Wrapped L1 of dq PK->HO (holding arm) + RG->PL (receiving arm) through SubnetIK:
    8 hypotheses per pose, valid ones kept by FK error (all kept when none is valid, so an
    unreachable pose still gets a gradient), the combination minimising the cost."""
    N = b.pk.shape[0]
    H, R = ctx.holding, ctx.receiving
    T_w = torch.cat([b.pk, b.ho, b.rg, b.pl])  # (4N, 4, 4)
    T_bw = torch.cat([ctx.T_base_world[a].expand(N, 4, 4) for a in (H, H, R, R)])
    q_cur = torch.cat([ctx.q_home[a].expand(N, 6) for a in (H, H, R, R)])
    T_b = T_bw @ T_w
    sol = ik.solve(T_b, q_cur, check=False)
    q = sol.q  # (4N, 8, 6)
    with torch.no_grad():
        T_fk = fk_dh_torch(q) @ ctx.T_flange_grasp.to(q.dtype)
        dp, dr = pose_errors(T_fk, T_b[:, None])
        ok = (dp < p.ik_pos_tol) & (dr < p.ik_rot_tol)
        ok = ok | ~ok.any(dim=1, keepdim=True)
    qs, ms = q.split(N), ok.split(N)
    return smooth_cost(*qs, masks=ms)


def all_terms(ctx, b: KeyPoseBatch, p: EnergyParams, ik) -> dict[str, torch.Tensor]:
    """Every term's cost (N,) for the batch."""
    return {
        "smooth": smoothness(ctx, b, p, ik),
        "grasp_collision": grasp_collision(ctx, b, p),
        "handover_region": handover_region(ctx, b, p),
        "handover_orientation": handover_orientation(ctx, b, p),
        "handover_collision": handover_collision(ctx, b, p),
        "regrasp": regrasp(ctx, b, p),
    }
