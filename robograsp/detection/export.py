"""`robograsp detector export`: episodes -> an Ultralytics detection dataset.

Frames are sampled evenly over episodes and over time within each episode. The split is
by episode (no episode has frames on both sides), so validation measures generalisation
to new placements, as the paper's held-out evaluation does, and stratified by target, so
each target has about the same share of its episodes on each side. Labels are the ground-truth
grasp boxes of every object that is a *target* of its task and visible (the small block of
PickBig is a distractor and is not labelled; all four goods of PickGoods are).

With `obb` (`--obb`) the labels are the oriented boxes (/observations/object_obbs, episode
version 2) in Ultralytics' OBB format, `class x1 y1 x2 y2 x3 y3 x4 y4` (corners normalised
by the image width and height), for a `yolo11n-obb.yaml` model; data.yaml then says
`boxes: obb`, which `detector train` reads to pick the model.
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
from robograsp.tasks.grasp_box import obb_corners
from robograsp.tasks.registry import get_task


@dataclass(frozen=True)
class ExportConfig:
    dirs: tuple[Path, ...]
    out: Path
    frames: int = 400
    camera: str = "front"
    val_fraction: float = 0.2
    seed: int = 0
    obb: bool = False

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


@dataclass(frozen=True)
class FrameRef:
    """One sampled frame: an episode, a step, and the split it belongs to."""

    episode: Path
    step: int
    split: str

    @property
    def stem(self) -> str:
        return f"{self.episode.stem}_{self.step:04d}"


def stratified_val(groups: list[object], val_fraction: float, seed: int) -> set[int]:
    """Indices of the validation items: round(val_fraction * N) of them (at least one,
    unless N < 2), stratified by group. Within each group the items are shuffled and the
    i-th of n gets the key (i + 0.5) / n; the lowest keys go to validation (ties broken at
    random), so each group gives about val_fraction of its items."""
    if len(groups) < 2:
        return set()
    rng = np.random.default_rng(seed)
    members: dict[object, list[int]] = {}
    for index, group in enumerate(groups):
        members.setdefault(group, []).append(index)
    keyed = []
    for items in members.values():
        order = rng.permutation(len(items))
        keyed += [((rank + 0.5) / len(items), float(rng.random()), items[i])
                  for rank, i in enumerate(order)]
    keyed.sort()
    n_val = max(1, round(val_fraction * len(groups)))
    return {k[2] for k in keyed[:n_val]}


def split_episodes(paths: list[Path], val_fraction: float, seed: int) -> set[Path]:
    """The validation episodes, stratified by (task, target): every target with enough
    episodes is on both sides."""
    groups = []
    for path in paths:
        with EpisodeReader(path) as r:
            groups.append((r.meta.task, r.meta.target))
    return {paths[i] for i in stratified_val(groups, val_fraction, seed)}


def sample_frames(paths: list[Path], frames: int, val_fraction: float, seed: int
                  ) -> list[FrameRef]:
    """~`frames` frames evenly over episodes and time; whole episodes go to "val"
    (`split_episodes`)."""
    val = split_episodes(paths, val_fraction, seed)
    per_episode = max(1, frames // len(paths))
    refs = []
    for path in paths:
        with EpisodeReader(path) as r:
            n = len(r)
        steps = np.unique(np.linspace(0, n - 1, num=min(per_episode, n)).round().astype(int))
        refs += [FrameRef(path, int(t), "val" if path in val else "train") for t in steps]
    return refs


def write_data_yaml(out: Path, names: tuple[str, ...], obb: bool = False) -> Path:
    for split in ("train", "val"):
        (out / "images" / split).mkdir(parents=True, exist_ok=True)
        (out / "labels" / split).mkdir(parents=True, exist_ok=True)
    data_yaml = out / "data.yaml"
    data_yaml.write_text(yaml.safe_dump({
        "path": str(out.resolve()), "train": "images/train", "val": "images/val",
        "names": dict(enumerate(names)), "boxes": "obb" if obb else "axis-aligned"},
        sort_keys=False))
    return data_yaml


def write_frame(out: Path, ref: FrameRef, image: np.ndarray,
                boxes: list[tuple[float, ...]]) -> None:
    """Write one image and its YOLO label file: rows of (class, normalised numbers...),
    `class cx cy w h` or, for oriented boxes, `class x1 y1 ... x4 y4`."""
    cv2.imwrite(str(out / "images" / ref.split / f"{ref.stem}.jpg"),
                cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    lines = [" ".join([str(int(c)), *(f"{v:.6f}" for v in rest)]) for c, *rest in boxes]
    (out / "labels" / ref.split / f"{ref.stem}.txt").write_text(
        "\n".join(lines) + "\n" if lines else "")


def export_yolo_dataset(cfg: ExportConfig, progress: bool = False) -> ExportResult:
    paths = _episodes(cfg.dirs)
    names = class_names_for(paths)
    refs = sample_frames(paths, cfg.frames, cfg.val_fraction, cfg.seed)
    data_yaml = write_data_yaml(cfg.out, names, cfg.obb)
    by_episode: dict[Path, list[FrameRef]] = {}
    for ref in refs:
        by_episode.setdefault(ref.episode, []).append(ref)
    for path, episode_refs in tqdm(by_episode.items(), desc="export", unit="ep",
                                   disable=not progress):
        _export_episode(path, cfg, names, episode_refs)
    counts = {split: sum(r.split == split for r in refs) for split in ("train", "val")}
    val = {r.episode for r in refs if r.split == "val"}
    result = ExportResult(cfg.out, data_yaml, names, counts["train"], counts["val"],
                          tuple(p.name for p in paths if p not in val),
                          tuple(p.name for p in paths if p in val))
    (cfg.out / "split.json").write_text(json.dumps(
        {"train": list(result.train_episodes), "val": list(result.val_episodes)}, indent=1))
    return result


def _export_episode(path: Path, cfg: ExportConfig, names: tuple[str, ...],
                    refs: list[FrameRef]) -> None:
    with EpisodeReader(path) as r:
        if cfg.camera not in r.camera_names:
            raise ConfigError(f"{path}: no camera {cfg.camera!r}; cameras: "
                              f"{', '.join(r.camera_names)}")
        if cfg.obb and not r.has(schema.OBJECT_OBBS):
            raise ConfigError(f"{path}: no oriented boxes ({schema.OBJECT_OBBS}; episodes "
                              f"recorded before format version 2 have none): export it "
                              "without --obb")
        boxes = r.array(schema.OBJECT_OBBS if cfg.obb else schema.OBJECT_BOXES)
        info = r.cameras[cfg.camera]
        targets = set(get_task(r.meta.task).target_names)
        episode_names = list(r.meta.class_names)
        for ref in refs:
            labels: list[tuple[float, ...]] = []
            for box in boxes[ref.step]:
                name = episode_names[int(box[0])]
                if box[-1] <= 0 or name not in targets:
                    continue
                if cfg.obb:
                    # Corners past the image edge are clipped to it: Ultralytics drops a
                    # label with any coordinate outside [0, 1].
                    corners = obb_corners(box, info.width, info.height)
                    corners = np.clip(corners / [info.width, info.height], 0.0, 1.0)
                    labels.append((names.index(name), *corners.ravel()))
                else:
                    labels.append((names.index(name), *(float(v) for v in box[1:5])))
            write_frame(cfg.out, ref, r.image(cfg.camera, ref.step), labels)
