"""Observation encoder: per-camera feature pyramids, low-dim state and the grasp box, one
token per observation step.

As in Diffusion Policy, every BatchNorm is a GroupNorm (batch statistics and EMA weights do
not mix), each camera has its own encoder, and image features are pooled with a spatial
softmax (expected 2-D keypoint positions). The paper's encoder is a ResNet34 feature pyramid;
`small` is a 4-stage CNN of the same shape for CPUs.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
import torchvision
from torch import nn

from robograsp.errors import ConfigError
from robograsp.policies.config import PolicyConfig
from robograsp.policies.features import LOW_DIM_FIELDS


def group_norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(max(1, channels // 16), channels)


class SmallBackbone(nn.Module):
    """Four stride-2 stages (w, 2w, 4w, 8w channels); returns the last three."""

    def __init__(self, width: int) -> None:
        super().__init__()
        chans = [width, 2 * width, 4 * width, 8 * width]
        layers, c_in = [], 3
        for c in chans:
            layers.append(nn.Sequential(
                nn.Conv2d(c_in, c, 3, stride=2, padding=1, bias=False), group_norm(c),
                nn.ReLU(inplace=True),
                nn.Conv2d(c, c, 3, padding=1, bias=False), group_norm(c), nn.ReLU(inplace=True)))
            c_in = c
        self.stages = nn.ModuleList(layers)
        self.out_channels = chans[1:]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        return feats[1:]


class ResNetBackbone(nn.Module):
    """torchvision ResNet18/34 (random init unless a local weights file is given) with
    GroupNorm; returns layer2..layer4."""

    def __init__(self, name: str, weights: Path | None = None) -> None:
        super().__init__()
        factory = {"resnet18": torchvision.models.resnet18,
                   "resnet34": torchvision.models.resnet34}[name]
        net = factory(weights=None, norm_layer=group_norm)
        if weights is not None:
            load_backbone_weights(net, weights)
        self.stem = nn.Sequential(net.conv1, net.bn1, net.relu, net.maxpool, net.layer1)
        self.layers = nn.ModuleList([net.layer2, net.layer3, net.layer4])
        self.out_channels = [128, 256, 512]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(x)
        feats = []
        for layer in self.layers:
            x = layer(x)
            feats.append(x)
        return feats


def load_backbone_weights(net: nn.Module, path: Path) -> None:
    """Load a local torchvision-style state dict (BatchNorm statistics are dropped: the
    encoder uses GroupNorm). Missing file or no matching tensors is a clear error."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"--backbone-weights {path}: no such file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a bad file
        raise ConfigError(f"--backbone-weights {path}: not a torch state dict ({exc})") from None
    if isinstance(state, dict) and "state_dict" in state:
        state = state["state_dict"]
    own = net.state_dict()
    usable = {k: v for k, v in state.items() if k in own and own[k].shape == v.shape}
    if not usable:
        raise ConfigError(f"--backbone-weights {path}: no tensor matches the "
                          f"{type(net).__name__} backbone")
    net.load_state_dict(usable, strict=False)


class SpatialSoftmax(nn.Module):
    """(B, C, H, W) -> (B, 2K): the expected image position of K learned keypoint maps."""

    def __init__(self, channels: int, keypoints: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(channels, keypoints, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, h, w = x.shape
        logits = self.proj(x).flatten(2)  # (B, K, HW)
        attn = logits.softmax(dim=-1)
        ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype)
        grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
        ex = (attn * grid_x.reshape(1, 1, -1)).sum(-1)
        ey = (attn * grid_y.reshape(1, 1, -1)).sum(-1)
        return torch.cat([ex, ey], dim=-1).reshape(b, -1)


class FeaturePyramidEncoder(nn.Module):
    """One camera: backbone -> top-down feature pyramid -> spatial softmax per level."""

    def __init__(self, cfg: PolicyConfig, backbone_weights: Path | None = None) -> None:
        super().__init__()
        if cfg.backbone == "small":
            self.backbone: nn.Module = SmallBackbone(cfg.backbone_width)
        else:
            self.backbone = ResNetBackbone(cfg.backbone, backbone_weights)
        chans = self.backbone.out_channels
        c = cfg.fpn_channels
        self.lateral = nn.ModuleList([nn.Conv2d(ch, c, 1) for ch in chans])
        self.smooth = nn.ModuleList([nn.Sequential(nn.Conv2d(c, c, 3, padding=1), group_norm(c),
                                                   nn.ReLU(inplace=True)) for _ in chans])
        self.pool = nn.ModuleList([SpatialSoftmax(c, cfg.keypoints) for _ in chans])
        self.out_dim = 2 * cfg.keypoints * len(chans)
        # Images arrive in [0, 1]; centre them as ImageNet-trained weights expect.
        self.register_buffer("mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        feats = self.backbone((x - self.mean) / self.std)
        laterals = [lat(f) for lat, f in zip(self.lateral, feats)]
        for i in range(len(laterals) - 2, -1, -1):  # top-down: coarse context into fine maps
            laterals[i] = laterals[i] + F.interpolate(laterals[i + 1],
                                                      size=laterals[i].shape[-2:],
                                                      mode="nearest")
        return torch.cat([pool(smooth(f)) for pool, smooth, f in
                          zip(self.pool, self.smooth, laterals)], dim=-1)


class BoxTokenEncoder(nn.Module):
    """The grasp box as its own conditioning token: an MLP of the box features plus a learnt
    embedding that marks the token as a box (the transformer gives it its step's position)."""

    def __init__(self, box_dim: int, box_emb: int, n_emb: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(box_dim, box_emb), nn.GELU(),
                                 nn.Linear(box_emb, n_emb))
        self.kind = nn.Parameter(torch.randn(1, 1, n_emb) * 0.02)

    def forward(self, box: torch.Tensor) -> torch.Tensor:
        return self.mlp(box) + self.kind


class ObservationEncoder(nn.Module):
    """Images of every camera + low-dim state (+ grasp box for RoboGrasp) -> (B, To, n_emb),
    or (B, 2 To, n_emb) with `box_conditioning="token"`.

    `sum` (the paper's design): the grasp box has its own projection whose output is added to
    the step's token: the same as concatenating it to the other features before one linear
    layer, but it keeps every other parameter of RoboGrasp identical in name and shape to
    DP's. `token`: the box becomes a second token per step ([obs_1..obs_To, box_1..box_To]),
    so attention can weigh it apart from the image features instead of reading it out of a
    sum dominated by them.
    """

    def __init__(self, cfg: PolicyConfig, box_dim: int,
                 backbone_weights: Path | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.cameras = nn.ModuleDict({c: FeaturePyramidEncoder(cfg, backbone_weights)
                                      for c in cfg.cameras})
        feat_dim = sum(enc.out_dim for enc in self.cameras.values()) + len(LOW_DIM_FIELDS)
        self.project = nn.Sequential(nn.Linear(feat_dim, cfg.n_emb), nn.GELU(),
                                     nn.Linear(cfg.n_emb, cfg.n_emb))
        self.box_encoder: nn.Module | None = None
        self.tokens_per_step = 1
        if cfg.use_grasp_box:
            # Drawn from a fork of the RNG, so every module built after this one starts
            # from the same weights as DP's under the same seed: the ablation then differs
            # by the box alone, not by where the random stream happened to be.
            with torch.random.fork_rng(devices=[]):
                if cfg.box_conditioning == "token":
                    self.box_encoder = BoxTokenEncoder(box_dim, cfg.box_emb, cfg.n_emb)
                    self.tokens_per_step = 2
                else:
                    self.box_encoder = nn.Sequential(nn.Linear(box_dim, cfg.box_emb),
                                                     nn.GELU(),
                                                     nn.Linear(cfg.box_emb, cfg.n_emb))

    def forward(self, images: dict[str, torch.Tensor], low_dim: torch.Tensor,
                box: torch.Tensor | None) -> torch.Tensor:
        b, to = low_dim.shape[:2]
        feats = [self.cameras[c](images[c].flatten(0, 1)).reshape(b, to, -1)
                 for c in self.cfg.cameras]
        token = self.project(torch.cat([*feats, low_dim], dim=-1))
        if self.box_encoder is not None:
            if box is None:
                raise ConfigError("a RoboGrasp policy needs a grasp box input (use a "
                                  "confidence-0 box for 'no box')")
            if self.tokens_per_step == 2:
                return torch.cat([token, self.box_encoder(box)], dim=1)
            token = token + self.box_encoder(box)
        return token
