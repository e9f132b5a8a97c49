"""An MP4 video writer on PyAV: H.264 (libx264) or AV1 (libsvtav1), yuv420p.

The settings follow LeRobot's own encoder (`lerobot.datasets.video_utils.encode_video_frames`):
a keyframe every 2 frames (g=2) so any frame decodes after at most one other, crf 30, and
frame i has pts i in a 1/fps time base, so its timestamp is exactly i / fps.

Rollout videos (`robograsp.evaluation.video.write_video`) use the same writer: H.264
yuv420p is what every browser plays (OpenCV's mp4v, MPEG-4 Part 2, is not).
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from robograsp.errors import ConfigError

CODECS = {"h264": "libx264", "av1": "libsvtav1"}
# The `video.codec` LeRobot records in info.json (PyAV's codec canonical_name on read).
CANONICAL = {"h264": "h264", "av1": "av1"}
PIX_FMT = "yuv420p"


def codec_options(codec: str, gop: int = 2, crf: int = 30) -> dict[str, str]:
    options = {"g": str(gop), "crf": str(crf)}
    if codec == "av1":
        options["preset"] = "12"
    return options


def frame_rate(fps: float | Fraction) -> Fraction:
    """`fps` as an exact rate: whole numbers stay whole, others (29.97) become the nearest
    fraction with a denominator up to 1001 (30000/1001)."""
    rate = Fraction(fps).limit_denominator(1001)
    if rate <= 0:
        raise ConfigError(f"video frame rate must be > 0, got {fps}")
    return rate


class VideoWriter:
    """Write (H, W, 3) uint8 RGB frames to `path` at `fps`; call `close()` (or use `with`).

    `fps` may be fractional (a rollout's control rate); frame i is shown at i / fps."""

    def __init__(self, path: Path, fps: float | Fraction, width: int, height: int,
                 codec: str = "h264", *, gop: int = 2, crf: int = 30) -> None:
        if codec not in CODECS:
            raise ConfigError(f"unknown codec {codec!r}; valid choices: {', '.join(CODECS)}")
        if width % 2 or height % 2:
            raise ConfigError(f"{PIX_FMT} video needs an even image size, got {width}x{height}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.width, self.height, self.fps = width, height, fps
        self._time_base = 1 / frame_rate(fps)
        self.frames = 0
        # faststart: the index (moov) goes first, so a browser can start playing at once
        self._container = av.open(str(self.path), "w", options={"movflags": "faststart"})
        try:
            self._stream = self._container.add_stream(
                CODECS[codec], rate=frame_rate(fps), options=codec_options(codec, gop, crf))
            self._stream.width = width
            self._stream.height = height
            self._stream.pix_fmt = PIX_FMT
            self._stream.time_base = self._time_base
        except BaseException:
            self._container.close()
            raise

    def write(self, rgb: np.ndarray) -> None:
        if rgb.shape != (self.height, self.width, 3) or rgb.dtype != np.uint8:
            raise ConfigError(f"frame {self.frames} of {self.path.name} is {rgb.shape} "
                              f"{rgb.dtype}, expected ({self.height}, {self.width}, 3) uint8")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame.pts = self.frames
        frame.time_base = self._time_base
        self._container.mux(self._stream.encode(frame))
        self.frames += 1

    def close(self) -> None:
        if self._container is None:
            return
        try:
            self._container.mux(self._stream.encode(None))
        finally:
            self._container.close()
            self._container = None

    def __enter__(self) -> VideoWriter:  # noqa: PYI034  (3.10 has no typing.Self)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def video_info(path: Path) -> dict[str, object]:
    """The `info` block LeRobot stores per video feature (its `get_video_info`)."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec_context.codec.canonical_name,
            "video.pix_fmt": stream.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": int(stream.base_rate),
            "video.channels": 3,
            "has_audio": len(container.streams.audio) > 0,
        }
