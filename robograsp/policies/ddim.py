"""The diffusion schedule and the DDIM sampler the policies use, and the learning-rate
schedule of their training.

Written from the papers rather than imported: the cosine noise schedule of Nichol &
Dhariwal (2021, "Improved DDPM", eq. 17, betas capped at 0.999) and the deterministic
DDIM update of Song et al. (2021, eq. 12 with sigma = 0), epsilon prediction, the
predicted clean sample clipped to the normalised action range [-1, 1]. The library that
used to provide them (diffusers) took 1.5 s to import on top of torch and torchvision on
this 2-core machine, in every `robograsp train`, `eval` and app process that builds a
policy, for about sixty lines of arithmetic. tests/policies/test_ddim.py checks these
against diffusers' DDIMScheduler with the same settings: equal, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import torch

MAX_BETA = 0.999  # Nichol & Dhariwal: caps the last betas, where alpha_bar reaches 0


def cosine_betas(n: int) -> torch.Tensor:
    """(n,) float32 betas of the cosine schedule: alpha_bar(t) = cos^2((t + s) / (1 + s) *
    pi / 2) with s = 0.008, beta_i = 1 - alpha_bar((i + 1) / n) / alpha_bar(i / n)."""
    def alpha_bar(t: float) -> float:
        return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2

    return torch.tensor([min(1 - alpha_bar((i + 1) / n) / alpha_bar(i / n), MAX_BETA)
                         for i in range(n)], dtype=torch.float32)


class DDIM:
    """Noising for training (`add_noise`) and deterministic DDIM sampling in `steps`
    evenly spaced timesteps (`timesteps`, then `step` for each). Stateless once built, so
    one instance serves every call (and threads) of a policy."""

    def __init__(self, num_train_timesteps: int, steps: int) -> None:
        if not 1 <= steps <= num_train_timesteps:
            raise ValueError(f"DDIM steps must be in 1..{num_train_timesteps}, got {steps}")
        self.num_train_timesteps = num_train_timesteps
        self.steps = steps
        self.alphas_cumprod = torch.cumprod(1.0 - cosine_betas(num_train_timesteps), dim=0)
        # The step to t = -1 (past the last noise level) lands on the clean sample.
        self.final_alpha_cumprod = torch.tensor(1.0)
        self._stride = num_train_timesteps // steps
        # "Leading" spacing: 0, k, 2k, ... from the noisiest down, k = n // steps.
        self._timesteps = torch.from_numpy(
            (np.arange(steps) * self._stride).round()[::-1].astype(np.int64).copy())

    def timesteps(self, device: torch.device | str | None = None) -> torch.Tensor:
        return self._timesteps.to(device)

    def add_noise(self, clean: torch.Tensor, noise: torch.Tensor,
                  t: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(alpha_bar_t) x_0 + sqrt(1 - alpha_bar_t) eps, per batch row t."""
        alpha = self.alphas_cumprod.to(device=clean.device, dtype=clean.dtype)[t.to(clean.device)]
        shape = (-1,) + (1,) * (clean.ndim - 1)
        return (alpha ** 0.5).reshape(shape) * clean + ((1 - alpha) ** 0.5).reshape(shape) * noise

    def step(self, eps: torch.Tensor, t: torch.Tensor | int, x: torch.Tensor) -> torch.Tensor:
        """x_{t-k} from x_t and the predicted noise (DDIM, sigma = 0)."""
        t = int(t)
        prev = t - self._stride
        alpha = self.alphas_cumprod[t]
        alpha_prev = self.alphas_cumprod[prev] if prev >= 0 else self.final_alpha_cumprod
        clean = ((x - (1 - alpha) ** 0.5 * eps) / alpha ** 0.5).clamp(-1.0, 1.0)
        return alpha_prev ** 0.5 * clean + (1 - alpha_prev) ** 0.5 * eps


def cosine_with_warmup(optimizer: torch.optim.Optimizer, warmup_steps: int,
                       total_steps: int) -> torch.optim.lr_scheduler.LambdaLR:
    """Linear warm-up from 0 to the optimiser's rate over `warmup_steps`, then half a cosine
    down to 0 at `total_steps`. A LambdaLR, so its state_dict is the one checkpoints hold."""
    def factor(step: int) -> float:
        if step < warmup_steps:
            return step / max(1, warmup_steps)
        progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
        return max(0.0, 0.5 * (1.0 + math.cos(math.pi * progress)))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
