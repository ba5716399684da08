"""Pure-torch networks: PointNet cloud encoder, attention noise predictor, grasp discriminator.

Shapes: O objects, N points, B grasps per object, C features, D = 9 grasp vector.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import nn

from .representation import D


@dataclass(frozen=True)
class NetConfig:
    n_points: int = 256  #: points the encoder sees
    n_keys: int = 256  #: points the noise predictor attends to (first n_keys of the cloud)
    width: int = 128  #: token width of the noise predictor
    heads: int = 4
    blocks: int = 2
    disc_points: int = 256  #: points the discriminator sees
    disc_width: int = 96  #: per-point feature width of the discriminator

    def to_dict(self) -> dict:
        return asdict(self)


def _mlp(*dims: int, last_act: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        if i < len(dims) - 2 or last_act:
            layers.append(nn.GELU())
    return nn.Sequential(*layers)


class PointNetEncoder(nn.Module):
    """P (O, N, 3) scaled, centred coordinates -> point features (O, N, C), global (O, C)."""

    def __init__(self, c: int):
        super().__init__()
        self.local = _mlp(3, 64, 128, last_act=True)
        self.glob = _mlp(128, 256, c)
        self.mix = _mlp(128 + c, c, c)

    def forward(self, P: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.local(P)
        g = self.glob(h.max(dim=1).values)
        f = self.mix(torch.cat([h, g[:, None].expand(-1, h.shape[1], -1)], dim=-1))
        return f, g


def time_embedding(t: torch.Tensor, T: int, dim: int = 32) -> torch.Tensor:
    """Sinusoidal embedding of t / T, t (...,) -> (..., dim)."""
    half = dim // 2
    freqs = torch.exp(torch.arange(half, dtype=torch.float32) * (-math.log(1000.0) / half))
    a = (t.float() / T)[..., None] * freqs * 100.0
    return torch.cat([a.sin(), a.cos()], dim=-1)


class CrossBlock(nn.Module):
    """Grasp tokens (O, B, W) attend to point keys (O, N, W); then an MLP."""

    def __init__(self, w: int, heads: int):
        super().__init__()
        self.heads = heads
        self.ln1 = nn.LayerNorm(w)
        self.q = nn.Linear(w, w)
        self.o = nn.Linear(w, w)
        self.ln2 = nn.LayerNorm(w)
        self.ff = _mlp(w, 2 * w, w)

    def forward(self, h: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        O, B, W = h.shape
        H = self.heads
        q = self.q(self.ln1(h)).view(O, B, H, W // H).transpose(1, 2)  # (O,H,B,dh)
        a = torch.nn.functional.scaled_dot_product_attention(q, k, v)  # (O,H,B,dh)
        h = h + self.o(a.transpose(1, 2).reshape(O, B, W))
        return h + self.ff(self.ln2(h))


class NoisePredictor(nn.Module):
    """eps_theta(x_t, t | P): encoder + grasp tokens with cross-attention to the cloud."""

    def __init__(self, cfg: NetConfig, T: int):
        super().__init__()
        self.cfg, self.T = cfg, T
        w = cfg.width
        self.encoder = PointNetEncoder(w)
        self.inp = _mlp(D + 32, w, w)
        self.gproj = nn.Linear(w, w)
        self.kv = nn.ModuleList([nn.Linear(w, 2 * w) for _ in range(cfg.blocks)])
        self.blocks = nn.ModuleList([CrossBlock(w, cfg.heads) for _ in range(cfg.blocks)])
        self.out = nn.Sequential(nn.LayerNorm(w), nn.Linear(w, D))

    def encode(self, P: torch.Tensor) -> dict[str, torch.Tensor]:
        """P (O, N, 3) scaled centred cloud -> cached keys/values per block and the global."""
        f, g = self.encoder(P)
        f = f[:, : self.cfg.n_keys]
        O, N, W = f.shape
        H = self.cfg.heads
        kvs = []
        for lin in self.kv:
            k, v = lin(f).chunk(2, dim=-1)
            kvs.append(
                (
                    k.view(O, N, H, W // H).transpose(1, 2).contiguous(),
                    v.view(O, N, H, W // H).transpose(1, 2).contiguous(),
                )
            )
        return {"g": self.gproj(g), "kv": kvs}

    def forward(self, x: torch.Tensor, t: torch.Tensor, enc: dict) -> torch.Tensor:
        """x (O, B, D), t (O, B) long -> eps (O, B, D)."""
        te = time_embedding(t, self.T).to(x.dtype)
        h = self.inp(torch.cat([x, te], dim=-1)) + enc["g"][:, None]
        for blk, (k, v) in zip(self.blocks, enc["kv"]):
            h = blk(h, k, v)
        return self.out(h)


class GraspDiscriminatorNet(nn.Module):
    """Confidence logit from the cloud seen in each grasp's frame (PointNet, hand crop).

    Pg (O, B, N, 3) [m] points in the grasp frame -> logits (O, B). Points outside the crop
    box around the hand are ignored. Each max-pooled channel acts as a learned region
    detector in the grasp frame (is there material where a pad, finger or the palm would be).
    """

    #: crop box in the grasp frame [m]
    LO = (-0.09, -0.05, -0.01)
    HI = (0.09, 0.05, 0.24)

    def __init__(self, cfg: NetConfig):
        super().__init__()
        w = cfg.disc_width
        self.point = nn.Sequential(nn.Linear(3, 64), nn.ReLU(), nn.Linear(64, w), nn.ReLU())
        self.head = _mlp(w + 1, 128, 64, 1)

    def forward(self, Pg: torch.Tensor) -> torch.Tensor:
        lo = torch.tensor(self.LO, dtype=Pg.dtype)
        hi = torch.tensor(self.HI, dtype=Pg.dtype)
        inside = ((Pg >= lo) & (Pg <= hi)).all(-1, keepdim=True)  # (O,B,N,1)
        c = torch.tensor([0.0, 0.0, 0.19], dtype=Pg.dtype)
        lin1, relu, lin2, _ = self.point
        f = lin2(relu(lin1((Pg - c) / 0.05)))  # (O,B,N,w), ReLU applied after pooling
        f = f.masked_fill(~inside, -1e4)  # outside points never win
        f = torch.relu(f.max(dim=2).values)  # = max over inside points of ReLU features, or 0
        occ = inside.to(Pg.dtype).mean(2) * 10  # (O,B,1)
        return self.head(torch.cat([f, occ], dim=-1))[..., 0]
