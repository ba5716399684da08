"""Public models: GraspPrior (diffusion over grasps) and Discriminator (grasp confidence).

Frames: the cloud P (N, 3) [m] and every grasp T_obj_grasp (4x4) are in the same object
frame; grasps use the grasp frame of docs/frames.md §3 (origin at the gripper base, +z approach,
+x closing). Internally the cloud is centred on its mean c and grasp vectors x (9,) follow
grasp.representation (translation relative to c divided by t_scale, then the x and z axes).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from link.resources import checkpoints
from twin.files import atomic_save_torch

from . import representation as rep
from .networks import GraspDiscriminatorNet, NetConfig, NoisePredictor
from .scheduler import DDPMScheduler
from .validate import check_cloud, check_poses

CHECKPOINTS = checkpoints(__package__)  #: this package's data folder (link.resources)
PRIOR_CKPT = CHECKPOINTS / "grasp_prior.pt"
DISC_CKPT = CHECKPOINTS / "grasp_discriminator.pt"
POINT_SCALE = 0.1  #: [m] cloud coordinates are divided by this before the encoder


def subsample(P: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """n points of P (N, 3), a random permutation (with repeats only if N < n)."""
    rng = np.random.default_rng(seed)
    idx = rng.permutation(len(P))[:n] if len(P) >= n else rng.integers(len(P), size=n)
    return P[idx]


@dataclass(frozen=True)
class CloudFeatures:
    """Encoded cloud, reusable for many eps calls (one object)."""

    center: torch.Tensor  #: (3,) [m] cloud mean in the object frame
    enc: dict  #: network cache (keys/values per block, global feature), batch of one object


class GraspPrior:
    """Diffusion prior eps_theta(x_t, t | P) over grasps of one object cloud."""

    def __init__(self, net: NoisePredictor, t_scale: float, tcp_offset: float = 0.0):
        self.net = net.eval()
        self.t_scale = float(t_scale)  #: [m] translation scale of the grasp vector
        self.tcp_offset = float(tcp_offset)  #: [m] x encodes the point this far along +z
        self.noise_scale = 1.0  #: default reverse-step noise multiplier of sample()
        self.refine_steps = 0  #: default extra final (t = 1) denoising steps of sample()
        self.scheduler = DDPMScheduler.cosine(net.T)
        self.dim = rep.D

    # -- persistence ---------------------------------------------------------------------
    @staticmethod
    def load(path: str | Path = PRIOR_CKPT) -> GraspPrior:
        ck = torch.load(path, map_location="cpu", weights_only=False)
        net = NoisePredictor(NetConfig(**ck["config"]), ck["T"])
        net.load_state_dict({k: v.float() for k, v in ck["state_dict"].items()})
        prior = GraspPrior(net, ck["t_scale"], ck.get("tcp_offset", 0.0))
        prior.noise_scale = float(ck.get("noise_scale", 1.0))
        prior.refine_steps = int(ck.get("refine_steps", 0))
        return prior

    def save(self, path: str | Path = PRIOR_CKPT, **meta) -> None:
        sd = {k: v.half() if v.is_floating_point() else v for k, v in self.net.state_dict().items()}
        atomic_save_torch(
            path,
            {
                "config": self.net.cfg.to_dict(),
                "T": self.net.T,
                "t_scale": self.t_scale,
                "tcp_offset": self.tcp_offset,
                "noise_scale": self.noise_scale,
                "refine_steps": self.refine_steps,
                "state_dict": sd,
                "meta": meta,
            },
        )

    # -- the diffusion interface ---------------------------------------------------------
    def encode(self, P, seed: int = 0) -> CloudFeatures:
        """P (N, 3) object frame [m] -> CloudFeatures (encode once, call eps many times)."""
        P = check_cloud(P)
        c = P.mean(0)
        Ps = subsample(P - c, self.net.cfg.n_points, seed) / POINT_SCALE
        dtype = next(self.net.parameters()).dtype
        enc = self.net.encode(torch.from_numpy(Ps).to(dtype)[None])
        return CloudFeatures(torch.from_numpy(c).to(dtype), enc)

    def eps(self, x_t: torch.Tensor, t, feats: CloudFeatures) -> torch.Tensor:
        """Noise prediction (B, 9) for noisy grasp vectors x_t (B, 9) at step t (int or (B,)).

        Differentiable with respect to x_t (and the network weights).
        """
        if x_t.ndim != 2 or x_t.shape[1] != rep.D:
            raise ValueError(f"x_t must have shape (B, {rep.D}), got {tuple(x_t.shape)}")
        tt = torch.as_tensor(t, dtype=torch.long).expand(x_t.shape[0])
        if (tt < 1).any() or (tt > self.scheduler.T).any():
            raise ValueError(f"diffusion step t must be in 1..{self.scheduler.T}")
        return self.net(x_t[None], tt[None], feats.enc)[0]

    def to_pose(self, x: torch.Tensor, feats: CloudFeatures) -> torch.Tensor:
        """x (..., 9) -> T_obj_grasp (..., 4, 4), differentiable."""
        return rep.to_pose(x, self.t_scale, feats.center, self.tcp_offset)

    def from_pose(self, T: torch.Tensor, feats: CloudFeatures) -> torch.Tensor:
        """T_obj_grasp (..., 4, 4) -> x (..., 9), differentiable."""
        return rep.from_pose(T, self.t_scale, feats.center, self.tcp_offset)

    def refine_x(self, x: torch.Tensor, feats: CloudFeatures, steps: int) -> torch.Tensor:
        """Repeat the last (t = 1, noise-free) reverse step `steps` times on x (B, 9).

        Each step replaces x by the model's clean estimate from x read as a t = 1 sample
        (x - sqrt(1 - ab_1) eps) / sqrt(ab_1): a few of them pull the samples onto the grasp
        manifold (fewer misses and penetrations), many of them shrink the spread toward the
        modes (less coverage). Differentiable like eps.
        """
        for _ in range(steps):
            x = self.scheduler.mean(x, 1, self.eps(x, 1, feats))
        return x

    @torch.no_grad()
    def sample_x(
        self,
        feats: CloudFeatures,
        n: int,
        seed: int = 0,
        noise_scale: float = 1.0,
        refine_steps: int = 0,
    ) -> torch.Tensor:
        """DDPM ancestral sampling -> x_0 (n, 9); noise_scale < 1 lowers the temperature,
        refine_steps > 0 adds that many final t = 1 steps (refine_x). The defaults are the
        plain reverse process of the paper's eq. 4."""
        g = torch.Generator().manual_seed(int(seed))
        sch = self.scheduler
        x = torch.randn(n, rep.D, generator=g)
        for t in sch.timesteps:
            e = self.eps(x, t, feats)
            z = torch.randn(n, rep.D, generator=g) * noise_scale if t > 1 else torch.zeros(n, rep.D)
            x = sch.step(x, t, e, z)
        return self.refine_x(x, feats, refine_steps)

    def sample(
        self,
        P,
        n: int = 200,
        seed: int = 0,
        noise_scale: float | None = None,
        refine_steps: int | None = None,
    ) -> np.ndarray:
        """n grasps T_obj_grasp (n, 4, 4) float32 for the cloud P (N, 3) [m], object frame.

        noise_scale: reverse-step noise multiplier; refine_steps: extra final t = 1 steps
        (defaults: the checkpoint's, see the model card).
        """
        if n < 1:
            raise ValueError(f"number of grasps must be >= 1, got {n}")
        if refine_steps is not None and refine_steps < 0:
            raise ValueError(f"refine_steps must be >= 0, got {refine_steps}")
        feats = self.encode(P, seed)
        ns = self.noise_scale if noise_scale is None else noise_scale
        k = self.refine_steps if refine_steps is None else refine_steps
        with torch.no_grad():
            return self.to_pose(self.sample_x(feats, n, seed, ns, k), feats).numpy()


class Discriminator:
    """Grasp confidence conf(P, T_obj_grasp) in [0, 1] (sigmoid of the network logit)."""

    def __init__(self, net: GraspDiscriminatorNet, n_points: int):
        self.net = net.eval()
        self.n_points = n_points

    @staticmethod
    def load(path: str | Path = DISC_CKPT) -> Discriminator:
        ck = torch.load(path, map_location="cpu", weights_only=False)
        cfg = NetConfig(**ck["config"])
        net = GraspDiscriminatorNet(cfg)
        net.load_state_dict({k: v.float() for k, v in ck["state_dict"].items()})
        return Discriminator(net, cfg.disc_points)

    def save(self, cfg: NetConfig, path: str | Path = DISC_CKPT, **meta) -> None:
        sd = {k: v.half() if v.is_floating_point() else v for k, v in self.net.state_dict().items()}
        atomic_save_torch(path, {"config": cfg.to_dict(), "state_dict": sd, "meta": meta})

    def logits(self, P: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
        """P (N, 3), T (B, 4, 4) torch, object frame -> logits (B,), differentiable in T."""
        R, t = T[:, :3, :3], T[:, :3, 3]
        Pg = torch.matmul(P[None], R) - (t[:, None] @ R)  # (B, N, 3): R^T (p - t)
        return self.net(Pg[None])[0]

    @torch.no_grad()
    def score(self, P, T_obj_grasp, seed: int = 0) -> np.ndarray:
        """P (N, 3) [m], T_obj_grasp (B, 4, 4) same frame -> confidence (B,) in [0, 1]."""
        P = check_cloud(P)
        T = check_poses(T_obj_grasp)
        Ps = torch.from_numpy(subsample(P, self.n_points, seed))
        return torch.sigmoid(self.logits(Ps, torch.from_numpy(T))).numpy()


def sample_ranked(
    P,
    n: int = 50,
    seed: int = 0,
    oversample: int = 4,
    prior: GraspPrior | None = None,
    disc: Discriminator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """GraspGen-style inference: sample n * oversample grasps, keep the n most confident.

    Returns T_obj_grasp (n, 4, 4) and conf (n,), sorted by decreasing confidence.
    """
    prior = prior or GraspPrior.load()
    disc = disc or Discriminator.load()
    T = prior.sample(P, n * oversample, seed)
    conf = disc.score(P, T, seed)
    order = np.argsort(-conf, kind="stable")[:n]
    return T[order], conf[order]
