"""`robograsp detector export`: episodes -> an Ultralytics detection dataset.

Frames are sampled evenly over episodes and over time within each episode. The split is
by episode (no episode has frames on both sides), so validation measures generalisation
to new placements, as the paper's held-out evaluation does. Labels are the ground-truth
grasp boxes of every object that is a *target* of its task and visible (the small block of
PickBig is a distractor and is not labelled; all four goods of PickGoods are).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml
from tqdm import tqdm

from robograsp.data import schema
from robograsp.data.check import check_dataset
from robograsp.data.reader import EpisodeReader
from robograsp.errors import ConfigError
from robograsp.tasks.registry import get_task


@dataclass(frozen=True)
class ExportConfig:
    dirs: tuple[Path, ...]
    out: Path
    frames: int = 400
    camera: str = "front"
    val_fraction: float = 0.2
    seed: int = 0

    def __post_init__(self) -> None:
        if self.frames < 2:
            raise ConfigError(f"--frames must be >= 2, got {self.frames}")
        if not 0.0 < self.val_fraction < 1.0:
            raise ConfigError(f"val fraction must be in (0, 1), got {self.val_fraction}")


@dataclass(frozen=True)
class ExportResult:
    out: Path
    data_yaml: Path
    names: tuple[str, ...]
    train_frames: int
    val_frames: int
    train_episodes: tuple[str, ...]
    val_episodes: tuple[str, ...]

    def to_json(self) -> dict[str, object]:
        return {"data": str(self.data_yaml), "names": list(self.names),
                "train_frames": self.train_frames, "val_frames": self.val_frames,
                "train_episodes": len(self.train_episodes),
                "val_episodes": len(self.val_episodes)}


def _episodes(dirs: tuple[Path, ...]) -> list[Path]:
    paths: list[Path] = []
    for d in dirs:
        report = check_dataset(d, decode_images=False)
        if report.bad:
            first = next(iter(report.bad.items()))
            raise ConfigError(f"{d}: {len(report.bad)} bad episode(s), e.g. {first[1][0]}; "
                              "fix or move them before exporting")
        paths += report.good
    if len(paths) < 2:
        raise ConfigError(f"need at least 2 episodes to split train/val, found {len(paths)} "
                          f"in {', '.join(map(str, dirs))}")
    return sorted(paths)


def class_names_for(paths: list[Path]) -> tuple[str, ...]:
    """The detector's classes: the target objects of every task in the episodes."""
    names: list[str] = []
    for path in paths:
        with EpisodeReader(path) as r:
            for target in get_task(r.meta.task).target_names:
                if target not in names:
                    names.append(target)
    return tuple(names)


def export_yolo_dataset(cfg: ExportConfig, progress: bool = False) -> ExportResult:
    paths = _episodes(cfg.dirs)
    names = class_names_for(paths)
    rng = np.random.default_rng(cfg.seed)
    order = rng.permutation(len(paths))
    n_val = max(1, int(round(cfg.val_fraction * len(paths))))
    val = {paths[i] for i in order[:n_val]}
    per_episode = max(1, cfg.frames // len(paths))
    counts = {"train": 0, "val": 0}
    for split in counts:
        (cfg.out / "images" / split).mkdir(parents=True, exist_ok=True)
        (cfg.out / "labels" / split).mkdir(parents=True, exist_ok=True)
    for path in tqdm(paths, desc="export", unit="ep", disable=not progress):
        split = "val" if path in val else "train"
        counts[split] += _export_episode(path, cfg, names, per_episode, split)
    data_yaml = cfg.out / "data.yaml"
    data_yaml.write_text(yaml.safe_dump({
        "path": str(cfg.out.resolve()), "train": "images/train", "val": "images/val",
        "names": dict(enumerate(names))}, sort_keys=False))
    result = ExportResult(cfg.out, data_yaml, names, counts["train"], counts["val"],
                          tuple(p.name for p in paths if p not in val),
                          tuple(p.name for p in paths if p in val))
    (cfg.out / "split.json").write_text(json.dumps(
        {"train": list(result.train_episodes), "val": list(result.val_episodes)}, indent=1))
    return result


def _export_episode(path: Path, cfg: ExportConfig, names: tuple[str, ...], n: int,
                    split: str) -> int:
    with EpisodeReader(path) as r:
        if cfg.camera not in r.camera_names:
            raise ConfigError(f"{path}: no camera {cfg.camera!r}; cameras: "
                              f"{', '.join(r.camera_names)}")
        boxes = r.array(schema.OBJECT_BOXES)
        targets = set(get_task(r.meta.task).target_names)
        episode_names = list(r.meta.class_names)
        steps = np.unique(np.linspace(0, len(r) - 1, num=min(n, len(r))).round().astype(int))
        for t in steps:
            image = r.image(cfg.camera, int(t))
            stem = f"{path.stem}_{t:04d}"
            cv2.imwrite(str(cfg.out / "images" / split / f"{stem}.jpg"),
                        cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
            lines = []
            for box in boxes[t]:
                cls, cx, cy, w, h, conf = (float(v) for v in box)
                name = episode_names[int(cls)]
                if conf > 0 and name in targets:
                    lines.append(f"{names.index(name)} {cx:.6f} {cy:.6f} {w:.6f} {h:.6f}")
            (cfg.out / "labels" / split / f"{stem}.txt").write_text("\n".join(lines) + "\n"
                                                                    if lines else "")
        return len(steps)
