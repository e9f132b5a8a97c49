"""An MP4 video writer on PyAV: H.264 (libx264) or AV1 (libsvtav1), yuv420p.

The settings follow LeRobot's own encoder (`lerobot.datasets.video_utils.encode_video_frames`):
a keyframe every 2 frames (g=2) so any frame decodes after at most one other, crf 30, and
frame i has pts i in a 1/fps time base, so its timestamp is exactly i / fps.

Rollout videos (`robograsp.evaluation.video.write_video`) use the same writer: H.264
yuv420p is what every browser plays (OpenCV's mp4v, MPEG-4 Part 2, is not).

Every encoder call runs under `_scheduling_kept`: PyAV's AV1 encoder (SVT-AV1), run as
root, puts the calling thread and the ~40 threads it starts under SCHED_FIFO 99 and leaves
them there (PyAV 18.1.1, measured on the lab machines; H.264 does not). Every thread and
process started later from that thread inherits it: an AV1 export run as root on the
robot's PC would encode above the control loop (SCHED_FIFO 10), and so would whatever it
started afterwards.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from robograsp.errors import ConfigError

CODECS = {"h264": "libx264", "av1": "libsvtav1"}
# The `video.codec` LeRobot records in info.json (PyAV's codec canonical_name on read).
CANONICAL = {"h264": "h264", "av1": "av1"}
PIX_FMT = "yuv420p"


_REALTIME = tuple(getattr(os, name) for name in ("SCHED_FIFO", "SCHED_RR") if hasattr(os, name))


def _realtime_threads() -> set[int]:
    """This process's threads under a real-time policy (Linux; empty elsewhere)."""
    found = set()
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return found
    for tid in tids:
        try:
            if os.sched_getscheduler(int(tid)) in _REALTIME:
                found.add(int(tid))
        except OSError:
            pass  # the thread ended meanwhile
    return found


@contextmanager
def _scheduling_kept() -> Iterator[None]:
    """Undo what an encoder call did to scheduling: the calling thread gets its own policy
    back, and a thread of this process that turned real-time during the call (an encoder's
    worker) goes back to SCHED_OTHER. Threads that were real-time before (the app's loop
    link) are left alone."""
    if not hasattr(os, "sched_getscheduler"):
        yield
        return
    policy, priority = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    before = _realtime_threads()
    try:
        yield
    finally:
        if (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) != (policy, priority):
            os.sched_setscheduler(0, policy, os.sched_param(priority))
        for tid in _realtime_threads() - before:
            try:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass  # ended meanwhile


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
        with _scheduling_kept():  # the first call opens the encoder
            packets = self._stream.encode(frame)
        self._container.mux(packets)
        self.frames += 1

    @property
    def size(self) -> int:
        """Bytes on disk so far. The muxer creates the file at the encoder's first packet, and
        an encoder with look-ahead (SVT-AV1) may hold a short episode's frames back: until
        then nothing is on disk and the size is 0."""
        try:
            return self.path.stat().st_size
        except FileNotFoundError:
            return 0

    def close(self) -> None:
        if self._container is None:
            return
        try:
            with _scheduling_kept():
                packets = self._stream.encode(None)
            self._container.mux(packets)
        finally:
            with _scheduling_kept():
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
