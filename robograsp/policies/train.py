"""`robograsp train`: fit DP or RoboGrasp to recorded episodes.

Each step's randomness (batch indices, crops, box dropout, noise, timesteps, dropout) is
drawn from generators seeded by (seed, step, rank), so `--resume` from a checkpoint
continues exactly as an uninterrupted run would. Under `torchrun` every rank draws its own
batch and DistributedDataParallel averages the gradients; rank 0 writes the run folder.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from robograsp.policies import checkpoint
from robograsp.policies.config import PolicyConfig, TrainConfig, config_from_dict, config_to_dict
from robograsp.policies.ddim import cosine_with_warmup
from robograsp.policies.dataset import PolicyDataset, find_episodes
from robograsp.policies.ema import EMA
from robograsp.policies.features import LOW_DIM_FIELDS
from robograsp.policies.model import count_parameters
from robograsp.policies.registry import get_policy

METRICS = "metrics.jsonl"
CONFIG = "config.json"


@dataclass
class TrainResult:
    run_dir: Path
    checkpoint: Path
    steps: int
    final_loss: float
    samples_per_s: float
    wall_s: float
    parameters: int
    episodes: int
    samples: int
    extras: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"run_dir": str(self.run_dir), "checkpoint": str(self.checkpoint),
                "steps": self.steps, "final_loss": self.final_loss,
                "samples_per_s": self.samples_per_s, "wall_s": self.wall_s,
                "parameters": self.parameters, "episodes": self.episodes,
                "samples": self.samples, **self.extras}


@dataclass
class _Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def _init_distributed(device: str | None) -> tuple[_Dist, torch.device]:
    d = _Dist()
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        d = _Dist(int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"]),
                  int(os.environ.get("LOCAL_RANK", "0")))
        cuda = torch.cuda.is_available() and device != "cpu"
        dist.init_process_group("nccl" if cuda else "gloo")
        if cuda:
            torch.cuda.set_device(d.local_rank)
            return d, torch.device("cuda", d.local_rank)
        return d, torch.device("cpu")
    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    return d, torch.device(device)


def _to(batch: Any, device: torch.device) -> Any:
    if isinstance(batch, dict):
        return {k: _to(v, device) for k, v in batch.items()}
    return batch.to(device, non_blocking=True)


def _step_seed(seed: int, step: int, rank: int) -> int:
    return int(np.random.SeedSequence([seed, step, rank]).generate_state(1, np.uint64)[0]
               % (2**63))


def train_policy(data: list[Path], policy_cfg: PolicyConfig, train_cfg: TrainConfig,
                 out: Path, *, resume: bool = False, device: str | None = None,
                 backbone_weights: Path | None = None, include_failures: bool = False,
                 progress: bool | None = None) -> TrainResult:
    """Train (or with `resume`, continue) a policy in run folder `out`."""
    t_start = time.perf_counter()
    rank, dev = _init_distributed(device)
    # `num_threads` is this run's setting, not the caller's: torch's thread count is
    # process-wide, and an app or a test that trains in-process keeps its own afterwards.
    threads = torch.get_num_threads()
    try:
        return _train(data, policy_cfg, train_cfg, out, resume, dev, rank, backbone_weights,
                      include_failures, progress, t_start)
    finally:
        torch.set_num_threads(threads)
        if rank.world > 1:
            dist.destroy_process_group()


def native_bf16(dev: torch.device) -> bool:
    """Whether `dev` computes bfloat16 natively (autocast elsewhere is an emulation that
    costs far more than it saves)."""
    if dev.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if dev.type == "cpu":
        try:  # oneDNN's own test: AMX or AVX512-BF16
            return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
        except (AttributeError, RuntimeError):
            return False
    return False


def _train(data: list[Path], policy_cfg: PolicyConfig, train_cfg: TrainConfig, out: Path,
           resume: bool, dev: torch.device, rank: _Dist, backbone_weights: Path | None,
           include_failures: bool, progress: bool | None, t_start: float) -> TrainResult:
    state: dict[str, Any] | None = None
    if not resume and (out / checkpoint.CHECKPOINT_DIR / checkpoint.LAST).exists():
        raise checkpoint.CheckpointError(
            f"--out {out} already holds a trained run; pass --resume to continue it or "
            "choose a new --out (nothing was overwritten)")
    if resume:
        state = checkpoint.load(out, expect_policy=policy_cfg.policy)
        # The run's own config wins; only the step budget may grow.
        saved_policy = config_from_dict(PolicyConfig, state["policy_config"], state["path"])
        saved_train = config_from_dict(TrainConfig, state["train_config"], state["path"])
        train_cfg = TrainConfig(**{**config_to_dict(saved_train), "steps": train_cfg.steps})
        policy_cfg = saved_policy
    if train_cfg.precision == "auto":
        train_cfg = replace(train_cfg, precision="bf16" if native_bf16(dev) else "fp32")
    elif train_cfg.precision == "bf16" and not native_bf16(dev):
        print(f"warning: --precision bf16 on {dev}: this device has no native bfloat16 "
              "(no AMX or AVX512-BF16 on a CPU), so autocast emulates it, about 10x slower "
              "than fp32; --precision auto picks fp32 here", file=sys.stderr, flush=True)
    if train_cfg.num_threads:
        torch.set_num_threads(train_cfg.num_threads)
    show = (sys.stderr.isatty() if progress is None else progress) and rank.main
    paths = find_episodes(data)
    dataset = PolicyDataset(paths, policy_cfg, successful_only=not include_failures,
                            progress=show)
    if state is not None and state["data"]["fingerprint"] != dataset.fingerprint:
        raise checkpoint.CheckpointError(
            f"--resume {out}: the episodes differ from the ones this run started on "
            f"(fingerprint {dataset.fingerprint} vs {state['data']['fingerprint']})")

    torch.manual_seed(train_cfg.seed)  # the same initial weights on every rank
    model = get_policy(policy_cfg.policy).build(policy_cfg, dataset.box_dim,
                                                dataset.action_dim, backbone_weights).to(dev)
    if train_cfg.channels_last:
        model = model.to(memory_format=torch.channels_last)
    bf16 = train_cfg.precision == "bf16"
    ema = EMA(model, train_cfg.ema_power, train_cfg.ema_max_decay)
    optimizer = torch.optim.AdamW(model.parameters(), lr=train_cfg.lr,
                                  betas=(0.9, 0.95), weight_decay=train_cfg.weight_decay)
    scheduler = cosine_with_warmup(optimizer, train_cfg.warmup_steps, train_cfg.steps)
    step = 0
    if state is not None:
        model.load_state_dict(state["model"])
        ema.load_state_dict(state["ema"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["lr_scheduler"])
        step = int(state["step"])
    net: torch.nn.Module = model
    if rank.world > 1:
        net = DistributedDataParallel(model, device_ids=[dev.index] if dev.type == "cuda"
                                      else None)

    out.mkdir(parents=True, exist_ok=True)
    meta = {
        "policy": policy_cfg.policy, "policy_config": config_to_dict(policy_cfg),
        "train_config": config_to_dict(train_cfg), "class_names": dataset.class_names,
        "class_strategies": dataset.class_strategies,
        "cameras": list(policy_cfg.cameras), "action_layout": list(dataset.action_layout or ()),
        "low_dim_fields": list(LOW_DIM_FIELDS), "box_dim": dataset.box_dim,
        "action_dim": dataset.action_dim, "fps": dataset.fps, "tasks": dataset.tasks,
        "data": {"fingerprint": dataset.fingerprint, "episodes": len(dataset.episodes),
                 "samples": len(dataset), "files": [p.name for p in paths],
                 "skipped_unsuccessful": dataset.skipped},
    }
    if rank.main:
        (out / CONFIG).write_text(json.dumps({**meta, "world_size": rank.world}, indent=2))
        _trim_metrics(out / METRICS, step)

    def snapshot() -> Path:
        return checkpoint.save({
            **meta, "normalizers": {"action": dataset.action_normalizer.state_dict(),
                                    "low_dim": dataset.low_dim_normalizer.state_dict()},
            "model": model.state_dict(), "ema": ema.state_dict(),
            "optimizer": optimizer.state_dict(), "lr_scheduler": scheduler.state_dict(),
            "step": step}, out, step)

    bar = tqdm(total=train_cfg.steps, initial=step, desc=f"train {policy_cfg.policy}",
               unit="step", disable=not show)
    losses: list[float] = []
    t_log, samples_since = time.perf_counter(), 0
    rate = 0.0
    final_loss = float("nan")
    net.train()
    while step < train_cfg.steps:
        seed = _step_seed(train_cfg.seed, step, rank.rank)
        gen = torch.Generator().manual_seed(seed)
        torch.manual_seed(seed)  # dropout
        idx = np.random.default_rng(seed).integers(0, len(dataset), train_cfg.batch_size)
        batch = _to(dataset.batch(idx.tolist(), gen, train=True), dev)
        dev_gen = gen if dev.type == "cpu" else torch.Generator(dev).manual_seed(seed)
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=bf16):
            loss = net(batch, dev_gen)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        scheduler.step()
        ema.update(model)
        step += 1
        losses.append(float(loss.detach()))
        samples_since += train_cfg.batch_size * rank.world
        bar.update(1)
        if step % train_cfg.log_every == 0 or step == train_cfg.steps:
            now = time.perf_counter()
            rate = samples_since / max(now - t_log, 1e-9)
            final_loss = float(np.mean(losses))
            if rank.main:
                _append_metrics(out / METRICS, {
                    "step": step, "loss": final_loss, "lr": scheduler.get_last_lr()[0],
                    "samples_per_s": rate, "elapsed_s": now - t_start})
            bar.set_postfix(loss=f"{final_loss:.4f}", sps=f"{rate:.0f}")
            losses, t_log, samples_since = [], now, 0
        if rank.main and (step % train_cfg.checkpoint_every == 0 or step == train_cfg.steps):
            snapshot()
    bar.close()
    return TrainResult(
        run_dir=out, checkpoint=out / checkpoint.CHECKPOINT_DIR / checkpoint.LAST, steps=step, final_loss=final_loss,
        samples_per_s=rate, wall_s=time.perf_counter() - t_start,
        parameters=count_parameters(model), episodes=len(dataset.episodes),
        samples=len(dataset), extras={"policy": policy_cfg.policy, "device": str(dev),
                                      "world_size": rank.world})


def _append_metrics(path: Path, row: dict[str, float]) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(row) + "\n")


def _trim_metrics(path: Path, step: int) -> None:
    """On resume, drop lines logged after the checkpoint (they will be logged again)."""
    if not path.exists():
        return
    keep = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line).get("step", 0) <= step:
                keep.append(line)
        except json.JSONDecodeError:
            continue
    path.write_text("".join(k + "\n" for k in keep))


def read_metrics(run_dir: Path) -> list[dict[str, float]]:
    path = Path(run_dir) / METRICS
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a line being written while we read
    return rows
