"""Recorded episodes -> training windows for the diffusion policies.

Every episode is decoded once into memory at the policy's image size. A sample at step t
holds observations t-To+1 .. t (clamped at the episode start) and actions t-To+1 ..
t-To+H (padded with the first / last action), Diffusion Policy's windowing.
"""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from robograsp.data import schema
from robograsp.data.layout import episode_files
from robograsp.data.reader import EpisodeReader
from robograsp.errors import ConfigError, EpisodeError, TaskError
from robograsp.policies.config import PolicyConfig
from robograsp.policies.features import (box_feature_dim, box_features, center_crop, low_dim,
                                         random_crop, resize_image)
from robograsp.policies.normalizer import MinMaxNormalizer
from robograsp.tasks.objects import GRASP_STRATEGIES
from robograsp.tasks.registry import grasp_strategy


class DatasetError(ConfigError):
    """The training data is missing, empty or inconsistent."""


def find_episodes(dirs: Sequence[str | Path]) -> list[Path]:
    """Every episode file under `dirs` (searched recursively; trash/ and quarantine/ set
    aside: robograsp/data/layout.py), sorted; errors if none."""
    paths: list[Path] = []
    for d in dirs:
        d = Path(d)
        if d.is_file() and d.suffix == schema.FILE_SUFFIX:
            paths.append(d)
        elif d.is_dir():
            paths.extend(episode_files(d))
        else:
            raise DatasetError(f"--data {d}: no such file or folder")
    if not paths:
        raise DatasetError(f"--data {', '.join(map(str, dirs))}: no {schema.FILE_SUFFIX} "
                           "episodes found (record some with `robograsp collect` or the app)")
    return sorted(set(paths))


@dataclass
class EpisodeArrays:
    path: Path
    images: dict[str, np.ndarray]  # camera -> (T, 3, h, w) uint8
    low_dim: np.ndarray  # (T, 4)
    boxes: np.ndarray  # (T, 6) as loaded, (T, box_feature_dim) once the vocabulary is known
    actions: np.ndarray  # (T, A)
    prompted: bool = False  # the box is the operator's prompt: it says which object
    obbs: np.ndarray | None = None  # (T, 7) as loaded, for a policy that reads the angle

    def __len__(self) -> int:
        return int(self.actions.shape[0])


def _episode_box(reader: EpisodeReader, source: str, angle: bool = False
                 ) -> tuple[np.ndarray, np.ndarray | None]:
    """The (T, 6) grasp boxes a policy trains with, per `source` (see PolicyConfig), and
    with `angle` the (T, 7) oriented boxes they came from (else None): the detector's
    beside its labels, the ground truth beside the ground truth, never one with the other."""
    t = len(reader)
    if reader.meta.prompt_box is not None:
        # Prompted tasks: the operator's box is the input for the whole episode. It is
        # drawn axis-aligned, so it says nothing about the angle (NO_OBB: orientation 0).
        box = np.tile(np.asarray(reader.meta.prompt_box, dtype=np.float64), (t, 1))
        return box, np.tile(np.asarray(schema.NO_OBB), (t, 1)) if angle else None
    if source in ("pred", "auto") and reader.has(schema.GRASP_BOX_PRED):
        if angle and not reader.has(schema.GRASP_OBB_PRED):
            raise EpisodeError(reader.path, f"no {schema.GRASP_OBB_PRED}: its labels come from "
                               "an axis-aligned detector; a policy that reads the box's angle "
                               "needs `detector label` with oriented weights (trained on "
                               "`detector export --obb`), or box_source gt")
        return (reader.array(schema.GRASP_BOX_PRED),
                reader.array(schema.GRASP_OBB_PRED) if angle else None)
    if source == "pred":
        raise EpisodeError(reader.path, f"no {schema.GRASP_BOX_PRED} (run `robograsp "
                           "detector label` first, or train with box_source gt/auto)")
    if angle and not reader.has(schema.GRASP_OBB):
        raise EpisodeError(reader.path, f"no {schema.GRASP_OBB} (recorded before episode "
                           "format version 2, or without oriented boxes): a policy that "
                           "reads the box's angle cannot train on it")
    return (reader.array(schema.GRASP_BOX),
            reader.array(schema.GRASP_OBB) if angle else None)


class PolicyDataset:
    """All training windows of a set of episodes, held in memory."""

    def __init__(self, paths: Sequence[Path], cfg: PolicyConfig, *,
                 successful_only: bool = True, progress: bool | None = None) -> None:
        self.cfg = cfg
        show = sys.stderr.isatty() if progress is None else progress
        self.episodes: list[EpisodeArrays] = []
        self.class_names: list[str] = []
        self.action_layout: tuple[str, ...] | None = None
        self.fps: float | None = None
        self.tasks: list[str] = []
        fingerprint = hashlib.sha256()
        skipped = 0
        metas = []
        for path in tqdm(paths, desc="load episodes", unit="ep", disable=not show):
            with EpisodeReader(path) as reader:
                meta = reader.meta
                if successful_only and not meta.success:
                    skipped += 1
                    continue
                self._check_consistent(reader)
                for name in meta.class_names:
                    if name not in self.class_names:
                        self.class_names.append(name)
                metas.append((reader.path, meta.class_names))
                if meta.task not in self.tasks:
                    self.tasks.append(meta.task)
                self.episodes.append(self._load(reader))
                fingerprint.update(f"{path.name}:{len(reader)}:{meta.created};".encode())
        if not self.episodes:
            raise DatasetError(f"none of the {len(paths)} episodes is usable "
                               f"({skipped} unsuccessful; pass successful_only=False / "
                               "--include-failures to train on them)")
        self.skipped = skipped
        self.fingerprint = fingerprint.hexdigest()[:16]
        # Boxes were loaded as raw 6-vectors; map class ids into the shared vocabulary now
        # that it is complete.
        self.class_strategies = (self._strategies(metas) if cfg.box_grasp_type else None)
        strategies = (None if self.class_strategies is None else
                      [GRASP_STRATEGIES.index(s) for s in self.class_strategies])
        for ep, (_, names) in zip(self.episodes, metas):
            index = [self.class_names.index(n) for n in names]
            ep.boxes = box_features(ep.boxes, index, len(self.class_names), ep.obbs,
                                    strategies)
            ep.obbs = None  # folded into the features
        self.low_dim_normalizer = MinMaxNormalizer.fit(
            np.concatenate([e.low_dim for e in self.episodes]))
        self.action_normalizer = MinMaxNormalizer.fit(
            np.concatenate([e.actions for e in self.episodes]))
        self._index = np.array([(e, t) for e, ep in enumerate(self.episodes)
                                for t in range(len(ep))], dtype=np.int64)

    def _strategies(self, metas: list[tuple[Path, Sequence[str]]]) -> list[str]:
        """The grasp strategy of every vocabulary class; a class with none is an error that
        names an episode carrying it."""
        out = []
        for name in self.class_names:
            try:
                out.append(grasp_strategy(name))
            except TaskError as exc:
                path = next(p for p, names in metas if name in names)
                raise EpisodeError(path, f"{exc}; box_grasp_type needs a strategy for "
                                   "every class") from None
        return out

    def _check_consistent(self, reader: EpisodeReader) -> None:
        meta = reader.meta
        missing = [c for c in self.cfg.cameras if c not in reader.camera_names]
        if missing:
            raise EpisodeError(reader.path, f"has cameras {list(reader.camera_names)}, the "
                               f"policy needs {list(self.cfg.cameras)} (missing {missing})")
        if self.action_layout is None:
            self.action_layout = tuple(meta.action_layout)
        elif tuple(meta.action_layout) != self.action_layout:
            raise EpisodeError(reader.path, f"action_layout {list(meta.action_layout)} differs "
                               f"from the other episodes' {list(self.action_layout)}")
        if self.fps is None:
            self.fps = float(meta.fps)
        elif abs(float(meta.fps) - self.fps) > 1e-6:
            raise EpisodeError(reader.path, f"recorded at {meta.fps} Hz, the other episodes at "
                               f"{self.fps} Hz; a policy acts at one rate")
        if len(reader) < 2:
            raise EpisodeError(reader.path, f"only {len(reader)} step(s); need at least 2")

    def _load(self, reader: EpisodeReader) -> EpisodeArrays:
        images = {c: np.stack([resize_image(im, self.cfg.image_size)
                               for im in reader.images(c)]) for c in self.cfg.cameras}
        actions = reader.array(schema.ACTION).astype(np.float32)
        boxes, obbs = _episode_box(reader, self.cfg.box_source, self.cfg.box_angle)
        return EpisodeArrays(
            path=reader.path, images=images,
            low_dim=low_dim(reader.array(schema.EE_POSE), reader.array(schema.GRIPPER)),
            boxes=boxes, actions=actions, prompted=reader.meta.prompt_box is not None,
            obbs=obbs)

    def __len__(self) -> int:
        return int(self._index.shape[0])

    @property
    def box_dim(self) -> int:
        return box_feature_dim(len(self.class_names), self.cfg.box_angle,
                               self.cfg.box_grasp_type)

    @property
    def action_dim(self) -> int:
        return int(self.episodes[0].actions.shape[1])

    def _window(self, t: int, n: int, start: int, length: int) -> np.ndarray:
        return np.clip(np.arange(start, start + length) + t, 0, n - 1)

    def batch(self, indices: Sequence[int], generator: torch.Generator,
              train: bool = True) -> dict[str, torch.Tensor | dict[str, torch.Tensor]]:
        """Samples `indices` (into 0..len-1) as model inputs: images {camera: (B, To, 3,
        h, w) float [0, 1], randomly cropped}, low_dim (B, To, 4) and action (B, H, A)
        normalised to [-1, 1], box (B, To, box_dim) with box dropout applied (never to a
        prompted episode's prompt box)."""
        cfg = self.cfg
        to, horizon = cfg.n_obs_steps, cfg.horizon
        images: dict[str, list[np.ndarray]] = {c: [] for c in cfg.cameras}
        lows, boxes, actions = [], [], []
        for i in indices:
            e, t = self._index[i]
            ep = self.episodes[e]
            n = len(ep)
            obs_t = self._window(t, n, -(to - 1), to)
            act_t = self._window(t, n, -(to - 1), horizon)
            for c in cfg.cameras:
                images[c].append(ep.images[c][obs_t])
            lows.append(ep.low_dim[obs_t])
            boxes.append(ep.boxes[obs_t])
            actions.append(ep.actions[act_t])
        box = torch.from_numpy(np.stack(boxes))
        if train and cfg.box_dropout > 0:
            # Dropout teaches "no detection"; a prompt is never missing (the operator gave
            # it), and without it a prompted task has no way to tell which item to pick.
            drop = torch.rand(box.shape[0], generator=generator) < cfg.box_dropout
            drop &= torch.tensor([not self.episodes[self._index[i][0]].prompted
                                  for i in indices])
            box[drop] = 0.0
        out_images = {}
        for c in cfg.cameras:
            im = torch.from_numpy(np.stack(images[c])).float().div_(255.0)
            out_images[c] = random_crop(im, cfg.crop_size, generator) if train \
                else center_crop(im, cfg.crop_size)
        return {
            "images": out_images,
            "low_dim": self.low_dim_normalizer.normalize(torch.from_numpy(np.stack(lows))),
            "box": box,
            "action": self.action_normalizer.normalize(torch.from_numpy(np.stack(actions))),
        }
