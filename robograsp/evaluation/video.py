"""Rollout videos: the front camera with the grasp box the policy was given."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from robograsp.data.export.video import VideoWriter
from robograsp.detection.draw import draw_boxes
from robograsp.errors import ConfigError


def annotate(frame: np.ndarray, box: np.ndarray) -> np.ndarray:
    """`frame` (H, W, 3 RGB) with `box` (6,) drawn when it has a confidence."""
    return draw_boxes(frame, np.asarray(box)[None], (), highlight=int(box[0]))


def _even(frame: np.ndarray) -> np.ndarray:
    """yuv420p needs an even width and height: repeat the last row / column if odd."""
    h, w = frame.shape[:2]
    if h % 2 or w % 2:
        frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
    return frame


def write_video(path: Path, frames: Sequence[np.ndarray], fps: float) -> Path:
    """Write RGB `frames` as an H.264 yuv420p MP4 (faststart), which browsers, VLC and
    OpenCV play; OpenCV's own mp4v (MPEG-4 Part 2) does not play in Chromium.

    Uses the dataset exporter's PyAV writer, with a keyframe every second (rollouts are
    watched, not randomly accessed like LeRobot frames) and crf 23.
    """
    if not frames:
        raise ConfigError(f"{path}: no frames to write")
    h, w = frames[0].shape[:2]
    path = Path(path)
    first = _even(frames[0])
    try:
        with VideoWriter(path, fps, first.shape[1], first.shape[0],
                         gop=max(1, round(fps)), crf=23) as writer:
            for i, f in enumerate(frames):
                if f.shape[:2] != (h, w):
                    raise ConfigError(f"{path}: frame {i} is {f.shape[1]}x{f.shape[0]}, the "
                                      f"first is {w}x{h}")
                writer.write(_even(np.asarray(f, dtype=np.uint8)))
    except BaseException:
        path.unlink(missing_ok=True)  # no half-written video
        raise
    return path
