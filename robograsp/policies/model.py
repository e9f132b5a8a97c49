"""The diffusion policy network: observation encoder + diffusion transformer + DDIM.

DP and RoboGrasp are this one class; `cfg.use_grasp_box` adds the box projection (or the box
token encoder) and nothing else (tests/policies checks the two parameter sets).
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from robograsp.policies.config import PolicyConfig
from robograsp.policies.ddim import DDIM
from robograsp.policies.encoders import ObservationEncoder
from robograsp.policies.transformer import TransformerForDiffusion


def make_scheduler(cfg: PolicyConfig) -> DDIM:
    # The cosine schedule; epsilon prediction; samples clipped to the normalised action
    # range [-1, 1] (robograsp/policies/ddim.py).
    return DDIM(cfg.num_train_timesteps, cfg.num_inference_steps)


class DiffusionPolicyModel(nn.Module):
    def __init__(self, cfg: PolicyConfig, box_dim: int, action_dim: int,
                 backbone_weights: Path | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.action_dim = action_dim
        self.obs_encoder = ObservationEncoder(cfg, box_dim, backbone_weights)
        self.noise_net = TransformerForDiffusion(
            action_dim=action_dim, horizon=cfg.horizon, n_obs_steps=cfg.n_obs_steps,
            n_emb=cfg.n_emb, n_head=cfg.n_head, n_layer=cfg.n_layer,
            n_cond_layers=cfg.n_cond_layers, p_drop_emb=cfg.p_drop_emb,
            p_drop_attn=cfg.p_drop_attn, tokens_per_step=self.obs_encoder.tokens_per_step)
        self.scheduler = make_scheduler(cfg)

    def encode(self, batch: dict) -> torch.Tensor:
        """(B, To * tokens_per_step, n_emb) tokens of a batch of histories. A step's tokens
        depend on that step alone (each camera frame is encoded by itself, the projection
        is per step), so a running policy encodes each step once, as a one-step batch, and
        `join_steps` reassembles the history."""
        return self.obs_encoder(batch["images"], batch["low_dim"],
                                batch["box"] if self.cfg.use_grasp_box else None)

    def forward(self, batch: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """The epsilon-prediction loss of one normalised batch (DatasetBatch layout)."""
        actions = batch["action"]
        tokens = self.encode(batch)
        noise = torch.randn(actions.shape, generator=generator, device=actions.device,
                            dtype=actions.dtype)
        t = torch.randint(0, self.scheduler.num_train_timesteps, (actions.shape[0],),
                          generator=generator, device=actions.device)
        noisy = self.scheduler.add_noise(actions, noise, t)
        return F.mse_loss(self.noise_net(noisy, t, tokens), noise)

    @torch.no_grad()
    def sample(self, batch: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """DDIM-sample (B, H, A) normalised actions conditioned on the observations."""
        return self.sample_tokens(self.encode(batch), generator)

    @staticmethod
    def join_steps(steps: list[torch.Tensor]) -> torch.Tensor:
        """`encode` of one-step batches, oldest first -> the (B, To * tokens_per_step, n_emb)
        tokens `encode` gives for the whole history ([obs_1..obs_To, box_1..box_To])."""
        return torch.stack(steps, dim=2).flatten(1, 2)

    @torch.no_grad()
    def sample_tokens(self, tokens: torch.Tensor, generator: torch.Generator | None = None,
                      unconditional: torch.Tensor | None = None,
                      guidance: float = 1.0) -> torch.Tensor:
        """DDIM-sample (B, H, A) normalised actions conditioned on encoded observations.

        With `unconditional` (the same steps encoded with "no box") and a `guidance` weight
        w, each denoising step uses classifier-free guidance on the box: eps_none +
        w (eps_box - eps_none). w = 1 is the plain conditional sample (and `unconditional`
        is then not used), w = 0 the policy without its box, w > 1 leans harder on the box.
        The unconditional model is the one box dropout trained."""
        b = tokens.shape[0]
        x = torch.randn((b, self.cfg.horizon, self.action_dim), generator=generator,
                        device=tokens.device, dtype=tokens.dtype)
        guided = unconditional is not None and guidance != 1.0
        if guided:
            assert unconditional is not None and unconditional.shape == tokens.shape
            both = torch.cat([tokens, unconditional])  # one noise-net call for the two
        scheduler = self.scheduler
        for t in scheduler.timesteps(tokens.device):
            if guided:
                eps_box, eps_none = self.noise_net(torch.cat([x, x]), t.expand(2 * b),
                                                   both).chunk(2)
                eps = eps_none + guidance * (eps_box - eps_none)
            else:
                eps = self.noise_net(x, t.expand(b), tokens)
            x = scheduler.step(eps, t, x)
        return x


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
