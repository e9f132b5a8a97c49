"""Rollout videos: the front camera with the grasp box the policy was given."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from robograsp.detection.draw import draw_boxes
from robograsp.errors import ConfigError


def annotate(frame: np.ndarray, box: np.ndarray) -> np.ndarray:
    """`frame` (H, W, 3 RGB) with `box` (6,) drawn when it has a confidence."""
    return draw_boxes(frame, np.asarray(box)[None], (), highlight=int(box[0]))


def write_video(path: Path, frames: Sequence[np.ndarray], fps: float) -> Path:
    """Write RGB `frames` as an MP4 (mp4v, plays in browsers and VLC)."""
    if not frames:
        raise ConfigError(f"{path}: no frames to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise ConfigError(f"{path}: OpenCV cannot write MP4 here")
    try:
        for f in frames:
            writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
    return path
