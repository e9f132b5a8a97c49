"""The episodes an export reads: found, opened, checked for consistency, loaded per step.

Every episode of one export must share fps, action layout and cameras (names and sizes);
the first file that differs from the first episode is named in the refusal.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robograsp.data import schema
from robograsp.data.check import _scan
from robograsp.data.export import fields
from robograsp.data.reader import EpisodeReader
from robograsp.errors import ConfigError, EpisodeError


@dataclass(frozen=True)
class EpisodeSummary:
    path: Path
    task: str
    target: str
    robot: str
    source: str
    success: bool
    fps: float
    steps: int
    action_layout: tuple[str, ...]
    cameras: tuple[tuple[str, int, int], ...]  # (name, width, height)
    has_pred: bool
    prompt_box: tuple[float, ...] | None

    @property
    def task_string(self) -> str:
        return fields.task_string(self.task, self.target)


@dataclass(frozen=True)
class Plan:
    """What an export will write: the episodes in order and their shared layout."""

    episodes: tuple[EpisodeSummary, ...]
    fps: int          # the exported rate [Hz]
    stride: int       # every stride-th recorded step is exported
    action_layout: tuple[str, ...]
    cameras: tuple[tuple[str, int, int], ...]
    has_prompt: bool

    def steps(self, ep: EpisodeSummary) -> np.ndarray:
        return np.arange(0, ep.steps, self.stride)


def _summary(path: Path) -> EpisodeSummary:
    with EpisodeReader(path) as ep:
        meta = ep.meta
        steps = len(ep)
        if steps < 1:
            raise EpisodeError(path, "the episode has no steps")
        cams = tuple((name, info.width, info.height) for name, info in ep.cameras.items())
        for name, _, _ in cams:
            if ep.num_images(name) != steps:
                raise EpisodeError(path, f"camera {name!r} has {ep.num_images(name)} frames "
                                         f"for {steps} steps")
        return EpisodeSummary(
            path=path, task=meta.task, target=meta.target, robot=meta.robot,
            source=meta.source, success=bool(meta.success), fps=float(meta.fps), steps=steps,
            action_layout=tuple(meta.action_layout), cameras=cams,
            has_pred=ep.has(schema.GRASP_BOX_PRED),
            prompt_box=None if meta.prompt_box is None else tuple(meta.prompt_box))


def plan_export(root: Path, fps: float | None = None) -> Plan:
    """Find the episodes under `root`, check that they agree, and fix the output rate.

    fps: the exported rate; it must divide the recorded rate (every k-th step is kept).
    Default: the recorded rate, which must then be a whole number of Hz (LeRobot's fps is
    an int). Raises EpisodeError naming a bad or inconsistent file, ConfigError otherwise.
    """
    paths, _partial = _scan(Path(root))
    if not paths:
        raise ConfigError(f"no episodes (*{schema.FILE_SUFFIX}) under {str(root)!r}")
    summaries = [_summary(p) for p in paths]
    first = summaries[0]
    for s in summaries[1:]:
        for what, mine, theirs in (("fps", s.fps, first.fps),
                                   ("action_layout", s.action_layout, first.action_layout),
                                   ("cameras (name, width, height)", s.cameras, first.cameras)):
            if mine != theirs:
                raise EpisodeError(s.path, f"{what} is {mine!r} but the first episode "
                                           f"{first.path.name} has {theirs!r}; one export "
                                           "holds episodes of one layout only")
    recorded = first.fps
    out_fps = recorded if fps is None else float(fps)
    if out_fps <= 0:
        raise ConfigError(f"--fps must be > 0, got {fps}")
    ratio = recorded / out_fps
    stride = round(ratio)
    if stride < 1 or not math.isclose(ratio, stride, rel_tol=1e-6):
        raise ConfigError(f"--fps {out_fps:g} must divide the recorded rate {recorded:g} Hz "
                          "(every k-th step is kept)")
    if not math.isclose(out_fps, round(out_fps), rel_tol=1e-9):
        raise ConfigError(f"the exported rate {out_fps:g} Hz is not a whole number of Hz "
                          "(LeRobot stores fps as an int); pass --fps")
    return Plan(episodes=tuple(summaries), fps=round(out_fps), stride=stride,
                action_layout=first.action_layout, cameras=first.cameras,
                has_prompt=any(s.prompt_box is not None for s in summaries))


@dataclass
class Steps:
    """One episode's exported per-step arrays (float64), rows = exported steps."""

    ee_pose: np.ndarray      # (T, 7)
    gripper: np.ndarray      # (T, 1)
    action: np.ndarray       # (T, A)
    grasp_box: np.ndarray    # (T, 6)
    grasp_box_pred: np.ndarray  # (T, 6), zeros (no box) where the episode has none
    prompt_box: np.ndarray   # (T, 6), zeros where the episode has none

    def __len__(self) -> int:
        return len(self.action)


def load_steps(ep: EpisodeReader, summary: EpisodeSummary, idx: np.ndarray) -> Steps:
    n = len(idx)
    pred = (ep.array(schema.GRASP_BOX_PRED)[idx] if summary.has_pred
            else np.zeros((n, 6)))
    prompt = np.tile(np.asarray(summary.prompt_box or schema.NO_BOX, dtype=np.float64), (n, 1))
    return Steps(ee_pose=ep.array(schema.EE_POSE)[idx],
                 gripper=ep.array(schema.GRIPPER)[idx].reshape(n, 1),
                 action=ep.array(schema.ACTION)[idx], grasp_box=ep.array(schema.GRASP_BOX)[idx],
                 grasp_box_pred=pred, prompt_box=prompt)


def frames(ep: EpisodeReader, camera: str, idx: np.ndarray) -> Iterator[np.ndarray]:
    """The exported frames of `camera`, (H, W, 3) uint8 RGB each."""
    for t in idx:
        yield ep.image(camera, int(t))


def refuse_existing(out: Path) -> None:
    out = Path(out)
    if out.is_dir() and any(out.iterdir()):
        raise ConfigError(f"--out {str(out)!r} exists and is not empty; choose a new folder")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} exists; choose a new path")


@contextmanager
def atomic_dir(out: Path) -> Iterator[Path]:
    """Yield a temp folder beside `out`; rename it to `out` only if the block succeeds, so
    an interrupted export leaves nothing at `out` (and no temp folder either)."""
    out = Path(out)
    refuse_existing(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        yield tmp
        refuse_existing(out)
        if out.is_dir():
            out.rmdir()  # an empty folder the user made
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextmanager
def atomic_file(out: Path) -> Iterator[Path]:
    """Yield a temp file path beside `out`; rename it to `out` only on success."""
    out = Path(out)
    if out.exists():
        raise ConfigError(f"--out {str(out)!r} exists; choose a new file")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if out.exists():
            raise ConfigError(f"--out {str(out)!r} appeared during the export; not replaced")
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
