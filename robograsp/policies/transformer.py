"""The diffusion action head: Diffusion Policy's `TransformerForDiffusion`, time and
observations as conditioning.

Conditioning tokens are [diffusion timestep, obs_1 .. obs_To] (and, with the grasp box as
its own token, box_1 .. box_To after them, each at its step's time); a small transformer
encoder applies causal self-attention across them (the obs-history attention). Action tokens
attend to each other causally and to the conditioning through cross-attention; action i may
only see conditioning tokens up to its own time, as in the reference implementation.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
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
                 p_drop_attn: float, tokens_per_step: int = 1) -> None:
        """tokens_per_step: conditioning tokens per observation step (1: one token; 2: the
        observation token and the grasp-box token). The extra tokens share their step's
        positional embedding, so this adds no parameter: what tells a box token from an
        observation token is learnt where the box is encoded."""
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
        # The time of each conditioning token: 0 for the timestep token (seen by all), k for
        # every token of observation step k (1..To).
        steps = torch.arange(1, n_obs_steps + 1)
        cond_time = torch.cat([torch.zeros(1, dtype=torch.long), steps.repeat(tokens_per_step)])
        self.register_buffer("cond_time", cond_time, persistent=False)
        # Action step i sits at time i - (To - 1); it may see the timestep token and every
        # conditioning token at or before its own time.
        t_action = torch.arange(horizon)[:, None]
        visible = (cond_time[None, :] == 0) | (cond_time[None, :] - 1 <= t_action)
        memory = torch.zeros(horizon, len(cond_time)).masked_fill(~visible, float("-inf"))
        self.register_buffer("memory_mask", memory, persistent=False)
        # Conditioning tokens attend to the timestep token and to tokens of their own or
        # earlier steps only, so the memory mask above really hides the future from each
        # action (with one token per step this is the plain causal mask).
        sees = cond_time[None, :] <= cond_time[:, None]
        cond_mask = torch.zeros(len(cond_time), len(cond_time)).masked_fill(~sees, float("-inf"))
        self.register_buffer("cond_mask", cond_mask, persistent=False)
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
        """sample (B, H, A) noisy actions, timestep (B,), obs_tokens (B, To * tokens_per_step,
        n_emb), every observation token first, then every box token ([obs_1..obs_To,
        box_1..box_To]) -> predicted noise (B, H, A)."""
        b = sample.shape[0]
        if timestep.ndim == 0:
            timestep = timestep.expand(b)
        cond = torch.cat([self.time_emb(timestep)[:, None], obs_tokens], dim=1)
        cond = self.drop(cond + self.cond_pos_emb[:, self.cond_time])
        cond = self.cond_encoder(cond, mask=self.cond_mask) if self.cond_is_transformer \
            else self.cond_encoder(cond)
        x = self.drop(self.input_emb(sample) + self.pos_emb)
        if self.training or torch.is_grad_enabled():
            x = self.decoder(x, cond, tgt_mask=self.causal_mask, memory_mask=self.memory_mask)
        else:
            x = self._decode_inference(x, cond)
        return self.head(self.ln_f(x))

    def _decode_inference(self, x: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        """The decoder stack without nn.TransformerDecoderLayer's per-call checks, over the
        same weights: at act() time (batch 1, a few dozen tokens) those checks, not the
        arithmetic, are most of a DDIM step. Pre-norm layers, GELU, no dropout (eval only);
        the same result as `self.decoder` to float rounding (tests/policies/test_model.py)."""
        for layer in self.decoder.layers:
            h = layer.norm1(x)
            x = x + _attend(layer.self_attn, h, h, self.causal_mask)
            x = x + _attend(layer.multihead_attn, layer.norm2(x), memory, self.memory_mask)
            x = x + layer.linear2(F.gelu(layer.linear1(layer.norm3(x))))
        return x


def _attend(mha: nn.MultiheadAttention, query: torch.Tensor, kv: torch.Tensor,
            mask: torch.Tensor) -> torch.Tensor:
    """nn.MultiheadAttention's arithmetic (packed in-projection, scaled dot product with an
    additive mask, out-projection) for batch-first inputs, with nothing else."""
    e, heads = query.shape[-1], mha.num_heads
    w, b = mha.in_proj_weight, mha.in_proj_bias
    if query is kv:
        q, k, v = F.linear(query, w, b).chunk(3, dim=-1)
    else:
        q = F.linear(query, w[:e], b[:e])
        k, v = F.linear(kv, w[e:], b[e:]).chunk(2, dim=-1)
    bsz, lq, lk = q.shape[0], q.shape[1], k.shape[1]
    q = q.view(bsz, lq, heads, e // heads).transpose(1, 2)
    k = k.view(bsz, lk, heads, e // heads).transpose(1, 2)
    v = v.view(bsz, lk, heads, e // heads).transpose(1, 2)
    out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask.to(q.dtype))
    return mha.out_proj(out.transpose(1, 2).reshape(bsz, lq, e))
