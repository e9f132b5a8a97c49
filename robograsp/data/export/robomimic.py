"""`robograsp dataset export --format robomimic`: episodes -> one robomimic HDF5 file.

Layout (robomimic's dataset format, https://robomimic.github.io/docs/datasets/overview.html):

    data                attrs total (all samples), env_args (JSON string)
    data/demo_<i>       attrs num_samples, plus our provenance (file, task, target, ...)
        actions         (T, A) float64, columns = action_layout
        rewards         (T,) 1 on the last step of a successful episode, else 0
        dones           (T,) 1 on the last step
        obs/<camera>_image  (T, H, W, 3) uint8 RGB
        obs/ee_pos (T, 3), obs/ee_quat (T, 4, x y z w), obs/gripper (T, 1),
        obs/grasp_box, obs/grasp_box_pred (T, 6) [, obs/prompt_box (T, 6)]
    mask/train, mask/valid   demo names (byte strings), split by episode 90/10

Written to a temp file beside OUT and renamed at the end.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from tqdm import tqdm

from robograsp.data.export import fields
from robograsp.data.export.lerobot import ExportResult
from robograsp.data.export.source import atomic_file, frames, load_steps, plan_export
from robograsp.data.reader import EpisodeReader
from robograsp.errors import ConfigError

# robomimic's EnvType: 1 robosuite, 2 gym, 3 iGibson. Ours is none of them; rollouts in
# robomimic need an env of that type, so train with rollouts off (see docs/datasets.md).
ENV_TYPE_GYM = 2


@dataclass(frozen=True)
class RobomimicExportConfig:
    root: Path
    out: Path
    fps: float | None = None
    valid_fraction: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.valid_fraction < 1.0:
            raise ConfigError(f"valid fraction must be in [0, 1), got {self.valid_fraction}")
        if Path(self.out).suffix not in (".hdf5", ".h5"):
            raise ConfigError(f"--out for robomimic is one .hdf5 file, got {str(self.out)!r}")


def split(n: int, valid_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """(train, valid) episode indices: about valid_fraction held out, at least one when
    there are 2 or more episodes, never all."""
    n_valid = 0 if n < 2 else min(n - 1, max(1, round(valid_fraction * n)))
    order = np.random.default_rng(seed).permutation(n)
    valid = sorted(int(i) for i in order[:n_valid])
    return [i for i in range(n) if i not in valid], valid


def export_robomimic(cfg: RobomimicExportConfig, *, progress: bool = False) -> ExportResult:
    out = Path(cfg.out)
    if out.exists():
        raise ConfigError(f"--out {str(out)!r} exists; choose a new file")
    plan = plan_export(Path(cfg.root), cfg.fps)
    first = plan.episodes[0]
    env_args = {"env_name": f"robograsp/{first.task}", "type": ENV_TYPE_GYM,
                "env_kwargs": {"robot": first.robot, "fps": plan.fps,
                               "action_layout": list(plan.action_layout),
                               "cameras": [c[0] for c in plan.cameras]}}
    tasks: list[str] = []
    total = 0
    with atomic_file(out) as tmp, h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        for i, summary in enumerate(tqdm(plan.episodes, desc="export robomimic", unit="ep",
                                         disable=not progress)):
            with EpisodeReader(summary.path) as ep:
                idx = plan.steps(summary)
                steps = load_steps(ep, summary, idx)
                n = len(steps)
                demo = data.create_group(f"demo_{i}")
                demo.create_dataset("actions", data=steps.action)
                rewards = np.zeros(n)
                if summary.success:
                    rewards[-1] = 1.0
                dones = np.zeros(n)
                dones[-1] = 1.0
                demo.create_dataset("rewards", data=rewards)
                demo.create_dataset("dones", data=dones)
                obs = demo.create_group("obs")
                for name, width, height in plan.cameras:
                    ds = obs.create_dataset(fields.robomimic_image_key(name),
                                            shape=(n, height, width, 3), dtype=np.uint8,
                                            chunks=(1, height, width, 3), compression="gzip",
                                            compression_opts=4)
                    for t, rgb in enumerate(frames(ep, name, idx)):
                        ds[t] = rgb
                obs.create_dataset("ee_pos", data=steps.ee_pose[:, :3])
                obs.create_dataset("ee_quat", data=fields.quat_wxyz_to_xyzw(steps.ee_pose[:, 3:7]))
                obs.create_dataset("gripper", data=steps.gripper)
                obs.create_dataset("grasp_box", data=steps.grasp_box)
                obs.create_dataset("grasp_box_pred", data=steps.grasp_box_pred)
                if plan.has_prompt:
                    obs.create_dataset("prompt_box", data=steps.prompt_box)
                demo.attrs["num_samples"] = n
                demo.attrs["task"] = summary.task_string
                demo.attrs["success"] = summary.success
                demo.attrs["source"] = summary.source
                demo.attrs["robograsp_file"] = summary.path.name
                total += n
                if summary.task_string not in tasks:
                    tasks.append(summary.task_string)
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps(env_args)
        train, valid = split(len(plan.episodes), cfg.valid_fraction, cfg.seed)
        mask = f.create_group("mask")
        mask.create_dataset("train", data=np.array([f"demo_{i}" for i in train], dtype="S"))
        mask.create_dataset("valid", data=np.array([f"demo_{i}" for i in valid], dtype="S"))
    return ExportResult("robomimic", out, len(plan.episodes), total, tuple(tasks))
