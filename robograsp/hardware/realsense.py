"""A RealSense D4xx as a camera source, through pyrealsense2: colour, optionally depth
aligned to colour, and the colour stream's intrinsics.

Where frames come from is injected (a FrameSource): `PipelineSource` opens a physical
camera with rs.pipeline; `QueueSource` reads any opened sensor through a frame_queue,
which is how the tests drive this class with `pyrealsense2.software_device()` and
synthetic frames, with no camera attached.
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass

import numpy as np
import pyrealsense2 as rs

from robograsp.errors import ConfigError, RoboGraspError
from robograsp.geometry import FloatArray
from robograsp.hardware.camera import CameraImage, CameraSource


class RealSenseError(RoboGraspError):
    """No camera, a wrong serial, or a stream that stopped delivering frames."""


@dataclass(frozen=True)
class RealSenseConfig:
    """name: the camera's name on the bus; serial: pick one device (default: the first);
    width/height [px] and fps [Hz] of the colour (and depth) stream; depth: also stream
    depth aligned to colour; timeout_ms: how long capture waits for a frame."""

    name: str = "front"
    serial: str | None = None
    width: int = 640
    height: int = 480
    fps: int = 30
    depth: bool = False
    timeout_ms: int = 200

    def __post_init__(self) -> None:
        if self.fps not in (6, 15, 30, 60, 90):
            raise ConfigError(f"--fps for a RealSense must be one of 6, 15, 30, 60, 90; "
                              f"got {self.fps}")


@dataclass(frozen=True)
class RawFrames:
    """colour: an rs.video_frame (rgb8 or bgr8); depth: an rs.depth_frame aligned to it."""

    color: "rs.video_frame"
    depth: "rs.depth_frame | None" = None


class FrameSource(abc.ABC):
    depth_scale: float | None = None

    @abc.abstractmethod
    def start(self) -> None: ...

    @abc.abstractmethod
    def stop(self) -> None: ...

    @abc.abstractmethod
    def wait(self, timeout_ms: int) -> RawFrames | None:
        """The next frames, or None when none came within timeout_ms."""


class PipelineSource(FrameSource):
    """A physical camera through rs.pipeline (needs a device plugged in)."""

    def __init__(self, cfg: RealSenseConfig) -> None:
        self.cfg = cfg
        self._pipeline = rs.pipeline()
        self._align = rs.align(rs.stream.color) if cfg.depth else None

    def start(self) -> None:
        c = rs.config()
        if self.cfg.serial:
            c.enable_device(self.cfg.serial)
        c.enable_stream(rs.stream.color, self.cfg.width, self.cfg.height, rs.format.rgb8,
                        self.cfg.fps)
        if self.cfg.depth:
            c.enable_stream(rs.stream.depth, self.cfg.width, self.cfg.height, rs.format.z16,
                            self.cfg.fps)
        try:
            profile = self._pipeline.start(c)
        except RuntimeError as exc:
            which = f"serial {self.cfg.serial}" if self.cfg.serial else "any serial"
            raise RealSenseError(f"RealSense ({which}): cannot start {self.cfg.width}x"
                                 f"{self.cfg.height}@{self.cfg.fps}: {exc}") from exc
        if self.cfg.depth:
            self.depth_scale = profile.get_device().first_depth_sensor().get_depth_scale()

    def stop(self) -> None:
        self._pipeline.stop()

    def wait(self, timeout_ms: int) -> RawFrames | None:
        ok, frames = self._pipeline.try_wait_for_frames(timeout_ms)
        if not ok:
            return None
        if self._align is not None:
            frames = self._align.process(frames)
            depth = frames.get_depth_frame()
            return RawFrames(frames.get_color_frame(), depth if depth else None)
        return RawFrames(frames.get_color_frame())


class QueueSource(FrameSource):
    """Colour frames from an already-opened sensor started into `queue` (rs.frame_queue)."""

    def __init__(self, queue: "rs.frame_queue", depth_scale: float | None = None) -> None:
        self.queue = queue
        self.depth_scale = depth_scale

    def start(self) -> None:
        pass

    def stop(self) -> None:
        pass

    def wait(self, timeout_ms: int) -> RawFrames | None:
        ok, frame = self.queue.try_wait_for_frame(timeout_ms)
        if not ok:
            return None
        return RawFrames(frame.as_video_frame())


def intrinsics_matrix(intr: "rs.intrinsics") -> FloatArray:
    """(3, 3) pinhole matrix [px] of a RealSense stream (distortion is not applied: D4xx
    colour streams are rectified)."""
    return np.array([[intr.fx, 0.0, intr.ppx], [0.0, intr.fy, intr.ppy], [0.0, 0.0, 1.0]])


class RealSenseCamera(CameraSource):
    def __init__(self, cfg: RealSenseConfig, source: FrameSource | None = None) -> None:
        self.cfg = cfg
        self.source = source or PipelineSource(cfg)
        self.camera_names = (cfg.name,)
        self.timeouts = 0

    def start(self) -> None:
        self.source.start()

    def stop(self) -> None:
        self.source.stop()

    def capture(self) -> list[CameraImage]:
        raw = self.source.wait(self.cfg.timeout_ms)
        if raw is None:
            self.timeouts += 1
            return []
        color = raw.color
        image = np.asanyarray(color.get_data())
        fmt = color.profile.format()
        if fmt == rs.format.bgr8:
            image = image[:, :, ::-1]
        elif fmt != rs.format.rgb8:
            raise RealSenseError(f"{self.cfg.name}: colour format {fmt} unsupported; "
                                 f"use rgb8 or bgr8")
        intr = color.profile.as_video_stream_profile().get_intrinsics()
        depth = np.asanyarray(raw.depth.get_data()).copy() if raw.depth is not None else None
        return [CameraImage(self.cfg.name, np.ascontiguousarray(image).copy(),
                            intrinsics_matrix(intr), time.time(), None, depth,
                            self.source.depth_scale if depth is not None else None)]
