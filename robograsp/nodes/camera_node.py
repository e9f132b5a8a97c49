"""A camera node: any camera source on one side, CameraFrame messages on the other.

Colour goes out as JPEG (about 28 KB for 640x480 at quality 90, against 920 KB raw), depth
as raw z16 with its scale. Each camera holds its own liveliness token, so the app shows
which camera is there, not just which node.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np
import zenoh

from robograsp.bus.protocol import CameraFrame, Keys
from robograsp.data import image_guard
from robograsp.errors import ConfigError
from robograsp.hardware.camera import CameraImage, CameraSource


@dataclass(frozen=True)
class CameraNodeConfig:
    """fps: publication rate [Hz] (a source slower than this sets the pace);
    jpeg_quality: 1..100."""

    fps: float = 30.0
    jpeg_quality: int = 90

    def __post_init__(self) -> None:
        if not 1.0 <= self.fps <= 120.0:
            raise ConfigError(f"--fps must be 1..120 Hz, got {self.fps}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"--jpeg-quality must be 1..100, got {self.jpeg_quality}")


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ConfigError("JPEG encoding failed")
    return buf.tobytes()


def decode_jpeg(data: bytes, width: int | None = None, height: int | None = None, *,
                where: str = "camera frame") -> np.ndarray:
    """(H, W, 3) uint8 RGB from a peer's JPEG bytes, its header checked first against the
    declared width x height [px] and the size limits (robograsp.data.image_guard).

    Raises FrameError (a RoboGraspError) naming `where` and the reason.
    """
    return image_guard.decode_jpeg(data, width, height, where=where)


def frames_of(image: CameraImage, seq: int, quality: int) -> list[CameraFrame]:
    """The bus messages of one capture: colour, then depth if present."""
    h, w = image.rgb.shape[:2]
    out = [CameraFrame(image.camera, "jpeg", w, h, encode_jpeg(image.rgb, quality),
                       image.intrinsics, seq, image.stamp, image.extrinsics)]
    if image.depth is not None:
        depth = np.ascontiguousarray(image.depth, dtype="<u2")
        out.append(CameraFrame(image.camera, "z16", depth.shape[1], depth.shape[0],
                               depth.tobytes(), image.intrinsics, seq, image.stamp,
                               image.extrinsics, image.depth_scale))
    return out


class CameraNode:
    """Publishes every camera of `source` at `config.fps` until stop()."""

    def __init__(self, session: zenoh.Session, keys: Keys, source: CameraSource,
                 config: CameraNodeConfig | None = None) -> None:
        self.session = session
        self.keys = keys
        self.source = source
        self.config = config or CameraNodeConfig()
        self.published = 0
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._tokens: list[zenoh.LivelinessToken] = []
        self._pubs: dict[str, tuple[zenoh.Publisher, zenoh.Publisher]] = {}

    def start(self) -> None:
        self.source.start()
        self._pubs = {c: (self.session.declare_publisher(self.keys.camera_frame(c)),
                          self.session.declare_publisher(self.keys.camera_depth(c)))
                      for c in self.source.camera_names}
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="camera-node", daemon=True)
        self._thread.start()
        self._tokens = [self.session.liveliness().declare_token(self.keys.camera_alive(c))
                        for c in self.source.camera_names]

    def stop(self) -> None:
        for token in self._tokens:
            token.undeclare()
        self._tokens = []
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None

    def _run(self) -> None:
        # Capture (and so any rendering context) lives on this thread, release too.
        try:
            self._loop()
        finally:
            self.source.stop()

    def _loop(self) -> None:
        period = 1.0 / self.config.fps
        next_t = time.monotonic()
        seq = 0
        while self._running.is_set():
            for image in self.source.capture():
                colour, depth = self._pubs[image.camera]
                for frame in frames_of(image, seq, self.config.jpeg_quality):
                    (depth if frame.encoding == "z16" else colour).put(frame.encode())
                self.published += 1
            seq += 1
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()
