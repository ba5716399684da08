"""DDPM scheduler with few steps (cosine schedule), its terms exposed for guided samplers.

Index convention: t = 1..T is a diffusion step; arrays are indexed by t and have length T + 1
with entry 0 meaning "clean" (alpha_bar[0] = 1). Reverse step (paper eq. 4):
x_{t-1} = (x_t - (1 - alpha_t) / sqrt(1 - alpha_bar_t) eps) / sqrt(alpha_t) + sigma_t z.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class DDPMScheduler:
    """alpha, alpha_bar, beta, sigma: (T + 1,) tensors indexed by t (entry 0 unused / clean)."""

    T: int
    beta: torch.Tensor
    alpha: torch.Tensor
    alpha_bar: torch.Tensor
    sigma: torch.Tensor  #: posterior std sqrt(beta_tilde_t); sigma[1] = 0

    @staticmethod
    def cosine(T: int = 10, s: float = 0.008, max_beta: float = 0.999) -> DDPMScheduler:
        if T < 1:
            raise ValueError(f"number of diffusion steps must be >= 1, got {T}")
        u = torch.arange(T + 1, dtype=torch.float64) / T
        f = torch.cos((u + s) / (1 + s) * torch.pi / 2) ** 2
        ab = f / f[0]
        beta = torch.zeros(T + 1, dtype=torch.float64)
        beta[1:] = (1 - ab[1:] / ab[:-1]).clamp(max=max_beta)
        alpha = 1 - beta
        ab = torch.cumprod(alpha, 0)
        var = torch.zeros(T + 1, dtype=torch.float64)
        var[1:] = beta[1:] * (1 - ab[:-1]) / (1 - ab[1:])
        return DDPMScheduler(
            T, beta.float(), alpha.float(), ab.float(), var.clamp_min(0).sqrt().float()
        )

    @property
    def timesteps(self) -> list[int]:
        """Reverse order T, T-1, ..., 1."""
        return list(range(self.T, 0, -1))

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        """Forward noising x_t = sqrt(ab_t) x0 + sqrt(1 - ab_t) eps; t (...,) long."""
        ab = self.alpha_bar[t][..., None]
        return ab.sqrt() * x0 + (1 - ab).sqrt() * eps

    def mean(self, x_t: torch.Tensor, t: int, eps: torch.Tensor) -> torch.Tensor:
        """Posterior mean mu_t(x_t, eps) of the reverse step."""
        a, ab = self.alpha[t], self.alpha_bar[t]
        return (x_t - (1 - a) / (1 - ab).sqrt() * eps) / a.sqrt()

    def step(self, x_t: torch.Tensor, t: int, eps: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """x_{t-1} = mu_t + sigma_t z."""
        return self.mean(x_t, t, eps) + self.sigma[t] * z
