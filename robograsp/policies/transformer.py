"""The diffusion action head: Diffusion Policy's `TransformerForDiffusion`, time and
observations as conditioning.

Conditioning tokens are [diffusion timestep, obs_1 .. obs_To]; a small transformer encoder
applies causal self-attention across them (the obs-history attention). Action tokens attend to
each other causally and to the conditioning through cross-attention; action i may only see
observation tokens up to its own time, as in the reference implementation.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SinusoidalEmbedding(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device) / (half - 1))
        args = t.float()[:, None] * freqs[None]
        return torch.cat([args.sin(), args.cos()], dim=-1)


class TransformerForDiffusion(nn.Module):
    def __init__(self, action_dim: int, horizon: int, n_obs_steps: int, n_emb: int,
                 n_head: int, n_layer: int, n_cond_layers: int, p_drop_emb: float,
                 p_drop_attn: float) -> None:
        super().__init__()
        self.horizon = horizon
        self.n_obs_steps = n_obs_steps
        self.input_emb = nn.Linear(action_dim, n_emb)
        self.pos_emb = nn.Parameter(torch.zeros(1, horizon, n_emb))
        self.time_emb = SinusoidalEmbedding(n_emb)
        self.cond_pos_emb = nn.Parameter(torch.zeros(1, 1 + n_obs_steps, n_emb))
        self.drop = nn.Dropout(p_drop_emb)
        self.cond_is_transformer = n_cond_layers > 0
        if n_cond_layers > 0:
            layer = nn.TransformerEncoderLayer(n_emb, n_head, 4 * n_emb, p_drop_attn,
                                               activation="gelu", batch_first=True,
                                               norm_first=True)
            self.cond_encoder: nn.Module = nn.TransformerEncoder(layer, n_cond_layers,
                                                                 enable_nested_tensor=False)
        else:
            self.cond_encoder = nn.Sequential(nn.Linear(n_emb, 4 * n_emb), nn.Mish(),
                                              nn.Linear(4 * n_emb, n_emb))
        layer = nn.TransformerDecoderLayer(n_emb, n_head, 4 * n_emb, p_drop_attn,
                                           activation="gelu", batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, n_layer)
        self.ln_f = nn.LayerNorm(n_emb)
        self.head = nn.Linear(n_emb, action_dim)

        causal = torch.triu(torch.full((horizon, horizon), float("-inf")), diagonal=1)
        self.register_buffer("causal_mask", causal, persistent=False)
        # Action step i sits at time i - (To - 1); it may see the timestep token and every
        # observation at or before its own time.
        t_action = torch.arange(horizon)[:, None]
        t_cond = torch.arange(1 + n_obs_steps)[None, :]  # 0 = timestep token
        visible = (t_cond == 0) | (t_cond - 1 <= t_action)
        memory = torch.zeros(horizon, 1 + n_obs_steps).masked_fill(~visible, float("-inf"))
        self.register_buffer("memory_mask", memory, persistent=False)
        # Observation tokens attend to the timestep token and to earlier observations only,
        # so the memory mask above really hides the future from each action.
        cond_causal = torch.triu(torch.full((1 + n_obs_steps, 1 + n_obs_steps),
                                            float("-inf")), diagonal=1)
        self.register_buffer("cond_mask", cond_causal, persistent=False)
        self.apply(self._init_weights)
        nn.init.normal_(self.pos_emb, std=0.02)
        nn.init.normal_(self.cond_pos_emb, std=0.02)

    @staticmethod
    def _init_weights(module: nn.Module) -> None:
        if isinstance(module, nn.Linear):
            nn.init.normal_(module.weight, std=0.02)
            if module.bias is not None:
                nn.init.zeros_(module.bias)
        elif isinstance(module, nn.LayerNorm):
            nn.init.ones_(module.weight)
            nn.init.zeros_(module.bias)

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor,
                obs_tokens: torch.Tensor) -> torch.Tensor:
        """sample (B, H, A) noisy actions, timestep (B,), obs_tokens (B, To, n_emb) ->
        predicted noise (B, H, A)."""
        b = sample.shape[0]
        if timestep.ndim == 0:
            timestep = timestep.expand(b)
        cond = torch.cat([self.time_emb(timestep)[:, None], obs_tokens], dim=1)
        cond = self.drop(cond + self.cond_pos_emb)
        cond = self.cond_encoder(cond, mask=self.cond_mask) if self.cond_is_transformer \
            else self.cond_encoder(cond)
        x = self.drop(self.input_emb(sample) + self.pos_emb)
        x = self.decoder(x, cond, tgt_mask=self.causal_mask, memory_mask=self.memory_mask)
        return self.head(self.ln_f(x))
