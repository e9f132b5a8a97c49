"""Side by side with the reference Diffusion Policy (real-stanford/diffusion_policy), at the
reference's size, in one run: training samples/s and act() latency.

    python -m benchmarks.reference_dp --reference DIR [--steps 6] [--acts 12] [--threads 2]
    DP_REFERENCE_DIR=DIR python -m benchmarks.reference_dp

DIR is a local checkout of real-stanford/diffusion_policy (the folder that holds the
`diffusion_policy` package). Its `TransformerForDiffusion` is imported from there at run
time; none of its code is in this project. Without a checkout the benchmark says so and
exits 0 (skipped).

Both models have the same observation encoders (this project's ResNet18-GroupNorm feature
pyramid per camera, 2 cameras, 76x76 crops of 84x84) and the same DDIM scheduler; they
differ in the noise network: this project's transformer (robograsp/policies/transformer.py)
against the reference's, both 8 layers x 256, 4 heads, horizon 10, 2 observation steps.
Training: one AdamW step of forward + backward per batch of 64, on a fixed batch of
realistic shapes, timed after a warm-up step, the models alternating. act(): one action
chunk with 10 DDIM steps from a fresh 2-step history (both models encode both steps, as the
reference's `predict_action` does at every call). A third row, where the CPU has native
bf16, is this project's model as `robograsp train --precision bf16 --channels-last` runs it
(the reference trains fp32).
`act_streaming_ms`: the same chunk the way `Policy` plans on a running robot, the older
step's tokens kept from when it arrived, so only the newest frame is encoded (the plan is the
same: tests/policies/test_training.py).
"""

from __future__ import annotations

import robograsp  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks.common import machine_info
from robograsp.policies.config import PolicyConfig
from robograsp.policies.features import box_feature_dim
from robograsp.policies.model import DiffusionPolicyModel, count_parameters
from robograsp.policies.train import native_bf16

ACTION_DIM = 4
BATCH = 64

# The reference's image policy at its own defaults, in this project's config.
SIZE = PolicyConfig(policy="dp", backbone="resnet18", image_size=(84, 84), crop_size=(76, 76),
                    n_obs_steps=2, horizon=10, n_action_steps=8, n_emb=256, n_head=4,
                    n_layer=8, n_cond_layers=0, p_drop_emb=0.0, p_drop_attn=0.3,
                    num_train_timesteps=100, num_inference_steps=10)


class ReferenceNoiseNet(torch.nn.Module):
    """The reference's TransformerForDiffusion behind this project's noise-net call
    (noisy actions, timesteps, observation tokens)."""

    def __init__(self, reference: type, cfg: PolicyConfig) -> None:
        super().__init__()
        self.net = reference(
            input_dim=ACTION_DIM, output_dim=ACTION_DIM, horizon=cfg.horizon,
            n_obs_steps=cfg.n_obs_steps, cond_dim=cfg.n_emb, n_layer=cfg.n_layer,
            n_head=cfg.n_head, n_emb=cfg.n_emb, p_drop_emb=cfg.p_drop_emb,
            p_drop_attn=cfg.p_drop_attn, causal_attn=True, time_as_cond=True,
            obs_as_cond=True, n_cond_layers=cfg.n_cond_layers)

    def forward(self, x: torch.Tensor, t: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        return self.net(x, t, cond=tokens)


def load_reference(root: Path) -> type:
    if not (root / "diffusion_policy" / "model" / "diffusion"
            / "transformer_for_diffusion.py").is_file():
        raise FileNotFoundError(f"{root}: no diffusion_policy/model/diffusion/"
                                "transformer_for_diffusion.py (a checkout of "
                                "real-stanford/diffusion_policy?)")
    sys.path.insert(0, str(root))
    from diffusion_policy.model.diffusion.transformer_for_diffusion import (
        TransformerForDiffusion,
    )
    return TransformerForDiffusion


def make_batch(cfg: PolicyConfig, box_dim: int, rng: np.random.Generator) -> dict:
    to, h, w = cfg.n_obs_steps, *cfg.crop_size
    return {
        "images": {c: torch.from_numpy(rng.random((BATCH, to, 3, h, w), np.float32))
                   for c in cfg.cameras},
        "low_dim": torch.from_numpy(rng.uniform(-1, 1, (BATCH, to, 4)).astype(np.float32)),
        "box": torch.zeros(BATCH, to, box_dim),
        "action": torch.from_numpy(rng.uniform(-1, 1, (BATCH, cfg.horizon, ACTION_DIM))
                                   .astype(np.float32)),
    }


def _train_step(model: torch.nn.Module, opt: torch.optim.Optimizer, batch: dict,
                gen: torch.Generator, bf16: bool = False) -> float:
    t0 = time.perf_counter()
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        loss = model(batch, gen)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return time.perf_counter() - t0


def run(reference: type, steps: int, acts: int) -> dict[str, object]:
    cfg = SIZE
    box_dim = box_feature_dim(2)
    torch.manual_seed(0)
    ours = DiffusionPolicyModel(cfg, box_dim, ACTION_DIM)
    torch.manual_seed(0)
    theirs = DiffusionPolicyModel(cfg, box_dim, ACTION_DIM)
    theirs.noise_net = ReferenceNoiseNet(reference, cfg)
    models = {"robograsp": ours, "reference": theirs}
    bf16 = {"robograsp": False, "reference": False}
    if native_bf16(torch.device("cpu")):
        # "robograsp_bf16": the same model as `robograsp train --precision bf16
        # --channels-last` trains it (docs/policies.md); the reference's runs fp32. Without
        # native bf16 it is an emulation about 10x slower, and `auto` would not pick it.
        torch.manual_seed(0)
        models["robograsp_bf16"] = DiffusionPolicyModel(cfg, box_dim, ACTION_DIM).to(
            memory_format=torch.channels_last)
        bf16["robograsp_bf16"] = True
    opts = {k: torch.optim.AdamW(m.parameters(), lr=1e-4) for k, m in models.items()}
    batch = make_batch(cfg, box_dim, np.random.default_rng(0))
    gen = torch.Generator().manual_seed(0)
    times: dict[str, list[float]] = {k: [] for k in models}
    for m in models.values():
        m.train()
    for name, m in models.items():  # warm-up: allocator, oneDNN kernels
        _train_step(m, opts[name], batch, gen, bf16[name])
    for _ in range(steps):  # alternating, so drift on a shared machine hits all alike
        for name, m in models.items():
            times[name].append(_train_step(m, opts[name], batch, gen, bf16[name]))
    act_ms: dict[str, list[float]] = {k: [] for k in models}
    stream_ms: list[float] = []
    one = {"images": {c: v[:1] for c, v in batch["images"].items()},
           "low_dim": batch["low_dim"][:1], "box": batch["box"][:1]}

    def step(k: int) -> dict:  # step k of `one` as a one-step batch
        return {"images": {c: v[:, k:k + 1] for c, v in one["images"].items()},
                "low_dim": one["low_dim"][:, k:k + 1], "box": one["box"][:, k:k + 1]}
    with torch.no_grad():
        for m in models.values():
            m.eval()
            m.sample(one, gen)
        for _ in range(acts):
            for name, m in models.items():
                t0 = time.perf_counter()
                with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16[name]):
                    m.sample(one, gen)
                act_ms[name].append((time.perf_counter() - t0) * 1000.0)
            older = ours.encode(step(0))  # encoded when it arrived, a period ago
            t0 = time.perf_counter()
            ours.sample_tokens(ours.join_steps([older, ours.encode(step(1))]), gen)
            stream_ms.append((time.perf_counter() - t0) * 1000.0)
    out: dict[str, object] = {"size": {"backbone": cfg.backbone, "crop": list(cfg.crop_size),
                                       "cameras": list(cfg.cameras), "n_emb": cfg.n_emb,
                                       "n_layer": cfg.n_layer, "horizon": cfg.horizon,
                                       "n_obs_steps": cfg.n_obs_steps, "batch": BATCH,
                                       "ddim_steps": cfg.num_inference_steps},
                              "threads": torch.get_num_threads()}
    for name, m in models.items():
        step_s = np.array(times[name])
        out[name] = {
            "noise_net_parameters": count_parameters(m.noise_net),
            "parameters": count_parameters(m),
            "train_samples_per_s_median": round(float(BATCH / np.median(step_s)), 2),
            "train_samples_per_s_range": [round(float(BATCH / step_s.max()), 2),
                                          round(float(BATCH / step_s.min()), 2)],
            "act_ms_p50": round(float(np.percentile(act_ms[name], 50)), 1),
            "act_ms_range": [round(min(act_ms[name]), 1), round(max(act_ms[name]), 1)],
        }
    out["robograsp"]["act_streaming_ms_p50"] = round(float(np.percentile(stream_ms, 50)), 1)  # type: ignore[index]
    out["robograsp"]["act_streaming_ms_range"] = [round(min(stream_ms), 1),  # type: ignore[index]
                                                  round(max(stream_ms), 1)]
    r, ref = out["robograsp"], out["reference"]
    out["train_ratio"] = round(r["train_samples_per_s_median"]  # type: ignore[index]
                               / ref["train_samples_per_s_median"], 3)  # type: ignore[index]
    out["act_ratio"] = round(ref["act_ms_p50"] / r["act_ms_p50"], 3)  # type: ignore[index]
    out["act_streaming_ratio"] = round(ref["act_ms_p50"]  # type: ignore[index]
                                       / r["act_streaming_ms_p50"], 3)  # type: ignore[index]
    if "robograsp_bf16" in out:
        fast_r = out["robograsp_bf16"]
        out["train_ratio_bf16"] = round(fast_r["train_samples_per_s_median"]  # type: ignore[index]
                                        / ref["train_samples_per_s_median"], 3)  # type: ignore[index]
        out["act_ratio_bf16"] = round(ref["act_ms_p50"] / fast_r["act_ms_p50"], 3)  # type: ignore[index]
    else:
        out["robograsp_bf16"] = "skipped: this CPU has no native bf16 (AMX / AVX512-BF16)"
    return out


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.reference_dp")
    parser.add_argument("--reference", type=Path, default=os.environ.get("DP_REFERENCE_DIR"),
                        help="a checkout of real-stanford/diffusion_policy "
                             "(default $DP_REFERENCE_DIR)")
    parser.add_argument("--steps", type=int, default=6, help="timed training steps each")
    parser.add_argument("--acts", type=int, default=12, help="timed act() calls each")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if args.reference is None:
        print("reference_dp: skipped: no --reference DIR or DP_REFERENCE_DIR (a checkout of "
              "real-stanford/diffusion_policy)")
        return 0
    try:
        reference = load_reference(Path(args.reference))
    except (FileNotFoundError, ImportError) as exc:
        print(f"reference_dp: skipped: {exc}")
        return 0
    if args.threads:
        torch.set_num_threads(args.threads)
    load = os.getloadavg()[0]
    result = run(reference, args.steps, args.acts)
    result["machine"] = {**machine_info(), "torch": torch.__version__,
                         "loadavg_1min": [load, os.getloadavg()[0]]}
    r, ref = result["robograsp"], result["reference"]
    print(f"training (batch {BATCH}): robograsp {r['train_samples_per_s_median']} samples/s, "
          f"reference {ref['train_samples_per_s_median']} (x{result['train_ratio']}); "
          f"act() 10 DDIM steps: robograsp {r['act_ms_p50']} ms, reference "
          f"{ref['act_ms_p50']} ms (x{result['act_ratio']} faster), streaming (only the "
          f"newest frame encoded) {r['act_streaming_ms_p50']} ms "
          f"(x{result['act_streaming_ratio']})")
    fast = result["robograsp_bf16"]
    print(f"with bf16 + channels-last: {fast['train_samples_per_s_median']} samples/s "  # type: ignore[index]
          f"(x{result['train_ratio_bf16']}), act() {fast['act_ms_p50']} ms "  # type: ignore[index]
          f"(x{result['act_ratio_bf16']})" if isinstance(fast, dict) else f"bf16: {fast}")
    print(json.dumps(result))
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
