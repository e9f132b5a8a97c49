"""Policy and training configuration, and the three presets of `robograsp train`.

DP and RoboGrasp share one `PolicyConfig`; they differ only by `use_grasp_box`, so the
ablation compares two models that are identical except for the grasp-box input. Policies
are found by name in registry.py; a registered third policy reads the fields it uses.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from robograsp.box_sources import TRAINING
from robograsp.errors import ConfigError, unknown_choice
from robograsp.policies.registry import get_policy

BACKBONES = ("small", "resnet18", "resnet34")
BOX_SOURCES = TRAINING  # robograsp/box_sources.py
BOX_CONDITIONING = ("sum", "token")
PRESETS = ("quick", "cpu", "paper")
PRECISIONS = ("fp32", "bf16", "auto")



def check_box_guidance(weight: object, upper: float | None = None) -> float:
    """The one check of a classifier-free guidance weight on the box (`Policy`, the app's
    policy runs, `reproduce`): a real number >= 0, and <= upper where the caller bounds it."""
    ok = (isinstance(weight, (int, float)) and not isinstance(weight, bool)
          and math.isfinite(weight) and weight >= 0 and (upper is None or weight <= upper))
    if not ok:
        wanted = ">= 0" if upper is None else f"in [0, {upper:g}]"
        raise ConfigError(f"box guidance must be a number {wanted}, got {weight!r}")
    return float(weight)

@dataclass(frozen=True)
class PolicyConfig:
    """The model. Sizes are in pixels (images) and feature channels (everything else).

    image_size: (H, W) every camera image is resized to; crop_size: (H, W) of the random crop
        in training and the centre crop at inference (DP's crop augmentation).
    backbone: per-camera image encoder; `small` is a 4-stage GroupNorm CNN for CPUs,
        `resnet18`/`resnet34` are torchvision ResNets (weights=None) with GroupNorm.
    fpn_channels: channels of each feature-pyramid level; every level is pooled with a
        spatial softmax into `keypoints` 2-D points.
    n_obs_steps / horizon / n_action_steps: observation history, predicted actions, and how
        many of them act() returns (the executed prefix).
    box_source: where the grasp box comes from in training: `pred` (detector labels, as the
        paper trains), `gt` (simulation ground truth), `auto` (pred when present, else gt).
        Prompted tasks always use the episode's prompt box.
    box_dropout: probability of training a sample with "no box" (confidence 0), so the
        policy degrades gracefully when the detector misses.
    box_conditioning: how the box enters the model: `sum` (the paper's: projected and added
        to the step's observation token) or `token` (its own token per step beside the
        observation token; robograsp/policies/encoders.py). DP ignores it.
    box_angle: the box features also carry the grasp box's orientation, from the oriented
        box it came from (features.box_orientation): for wrist-yaw tasks, where the box
        says how to turn the wrist as well as where to grasp. It needs oriented boxes
        wherever the box comes from: `grasp_obb` (gt) or `grasp_obb_pred` (pred) in the
        episodes, an oriented detector or the twin's ground truth at run time. A prompt is
        drawn axis-aligned and gives orientation 0.
    box_grasp_type: the box features also carry the grasp strategy of the box's class
        (handle, wall or diameter: robograsp.tasks.registry.grasp_strategy), so what a
        policy learns for one class carries to the others grasped the same way (the
        few-shot cups of PickCup share the strategy of a cup with ten times the demos).
        The class -> strategy map is stored in the checkpoint.
    """

    policy: str = "robograsp"
    cameras: tuple[str, ...] = ("front", "wrist")
    image_size: tuple[int, int] = (72, 96)
    crop_size: tuple[int, int] = (64, 88)
    backbone: str = "small"
    backbone_width: int = 16
    fpn_channels: int = 32
    keypoints: int = 16
    n_obs_steps: int = 2
    horizon: int = 16
    n_action_steps: int = 8
    n_emb: int = 128
    n_head: int = 4
    n_layer: int = 4
    n_cond_layers: int = 1
    p_drop_emb: float = 0.0
    p_drop_attn: float = 0.1
    box_emb: int = 32
    box_source: str = "auto"
    box_dropout: float = 0.1
    box_conditioning: str = "sum"
    box_angle: bool = False
    box_grasp_type: bool = False
    num_train_timesteps: int = 100
    num_inference_steps: int = 10

    @property
    def use_grasp_box(self) -> bool:
        return get_policy(self.policy).uses_box

    def __post_init__(self) -> None:
        get_policy(self.policy)  # ConfigError naming the registered policies
        if self.backbone not in BACKBONES:
            raise ConfigError(unknown_choice("backbone", self.backbone, BACKBONES))
        if self.box_source not in BOX_SOURCES:
            raise ConfigError(unknown_choice("box_source", self.box_source, BOX_SOURCES))
        if self.box_conditioning not in BOX_CONDITIONING:
            raise ConfigError(unknown_choice("box_conditioning", self.box_conditioning,
                                             BOX_CONDITIONING))
        if not isinstance(self.box_angle, bool):
            raise ConfigError(f"box_angle must be true or false, got {self.box_angle!r}")
        if self.box_angle and not self.use_grasp_box:
            raise ConfigError(f"box_angle: policy {self.policy!r} takes no grasp box")
        if not self.cameras:
            raise ConfigError("cameras: at least one camera is needed")
        for name, (h, w) in (("image_size", self.image_size), ("crop_size", self.crop_size)):
            if h < 16 or w < 16:
                raise ConfigError(f"{name} must be at least 16x16 px, got {h}x{w}")
        if self.crop_size[0] > self.image_size[0] or self.crop_size[1] > self.image_size[1]:
            raise ConfigError(f"crop_size {self.crop_size} is larger than image_size "
                              f"{self.image_size}")
        if self.n_obs_steps < 1:
            raise ConfigError(f"n_obs_steps must be >= 1, got {self.n_obs_steps}")
        if not 1 <= self.n_action_steps <= self.horizon - self.n_obs_steps + 1:
            raise ConfigError(
                f"n_action_steps must be in 1..horizon-n_obs_steps+1 "
                f"(= {self.horizon - self.n_obs_steps + 1}), got {self.n_action_steps}")
        if self.n_emb % self.n_head:
            raise ConfigError(f"n_emb ({self.n_emb}) must be divisible by n_head "
                              f"({self.n_head})")
        if not 0.0 <= self.box_dropout < 1.0:
            raise ConfigError(f"box_dropout must be in [0, 1), got {self.box_dropout}")
        if not 1 <= self.num_inference_steps <= self.num_train_timesteps:
            raise ConfigError("num_inference_steps must be in 1..num_train_timesteps")


@dataclass(frozen=True)
class TrainConfig:
    """The optimisation. lr follows a cosine schedule after `warmup_steps` of linear warmup;
    EMA decay warms up as in Diffusion Policy (power 0.75) up to `ema_max_decay`.

    precision: "fp32", or "bf16" for autocast of convolutions and matmuls to bfloat16
    (weights, optimiser state, the loss and normalisation stay float32; checkpoints are
    float32 either way), or "auto": bf16 where the device computes it natively (a CUDA card
    with bf16, a CPU with AMX or AVX512-BF16), else fp32; a run records what it resolved to.
    channels_last: NHWC convolutions, faster on CPUs with oneDNN.
    Measured on the 2-core dev machine (AMX, one thread, cpu preset, batch 64): 0.84 s a
    step in fp32, 0.43 s with both; on an AVX2-only AMD EPYC, bf16 is emulated and about
    10x slower than fp32 (docs/benchmarks.md)."""

    steps: int = 1000
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-3
    warmup_steps: int = 100
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999
    checkpoint_every: int = 1000
    log_every: int = 10
    seed: int = 0
    num_threads: int = 0  # 0: torch's default
    precision: str = "fp32"
    channels_last: bool = False

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise ConfigError(unknown_choice("precision", self.precision, PRECISIONS))
        if self.steps < 1:
            raise ConfigError(f"--steps must be >= 1, got {self.steps}")
        if self.batch_size < 1:
            raise ConfigError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.lr <= 0:
            raise ConfigError(f"lr must be > 0, got {self.lr}")
        if self.checkpoint_every < 1 or self.log_every < 1:
            raise ConfigError("checkpoint_every and log_every must be >= 1")


@dataclass(frozen=True)
class Preset:
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


def preset(name: str, policy: str) -> Preset:
    """The named preset for `policy` (any registered policy). Sizes of `cpu` are measured in
    docs/benchmarks.md (`python -m benchmarks.run policy`)."""
    if name == "quick":
        # CI smoke: seconds, not a useful policy.
        p = PolicyConfig(policy=policy, image_size=(40, 52), crop_size=(36, 48),
                         backbone_width=8, fpn_channels=16, keypoints=8, n_emb=64, n_head=4,
                         n_layer=2, n_cond_layers=1, box_emb=16, num_inference_steps=8,
                         p_drop_attn=0.0)
        t = TrainConfig(steps=60, batch_size=16, lr=2e-3, warmup_steps=10,
                        checkpoint_every=30, log_every=5)
    elif name == "cpu":
        # 8 DDIM steps: act() under 50 ms of one core; 8 and 10 steps scored the same on
        # PickBig (docs/benchmarks.md).
        p = PolicyConfig(policy=policy, num_inference_steps=8)
        t = TrainConfig()
    elif name == "paper":
        # The paper's sizes: ResNet34 FPN encoders, 2 obs / 16 actions, n_emb 256, 8 layers.
        p = PolicyConfig(policy=policy, image_size=(120, 160), crop_size=(108, 144),
                         backbone="resnet34", fpn_channels=128, keypoints=64, n_emb=256,
                         n_head=4, n_layer=8, n_cond_layers=2, p_drop_attn=0.3, box_emb=64,
                         num_inference_steps=16)
        t = TrainConfig(steps=100_000, batch_size=64, lr=1e-4, warmup_steps=1000,
                        checkpoint_every=5000, log_every=50)
    else:
        raise ConfigError(unknown_choice("preset", name, PRESETS))
    return Preset(p, t)


def config_to_dict(cfg: Any) -> dict[str, Any]:
    return asdict(cfg)


def config_from_dict(cls: type, data: dict[str, Any], where: str) -> Any:
    """Rebuild a config dataclass from a checkpoint's dict; unknown keys are an error that
    names `where` (the checkpoint), so an incompatible checkpoint fails clearly."""
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown {cls.__name__} field(s) {unknown} "
                          "(checkpoint from a newer RoboGrasp?)")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    return cls(**values)


def with_overrides(cfg: Any, **overrides: Any) -> Any:
    """`cfg` with the non-None overrides applied."""
    return replace(cfg, **{k: v for k, v in overrides.items() if v is not None})
