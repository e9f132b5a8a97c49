"""The camera: the one base class every camera source implements, wherever it runs.

A `CameraSource` captures images from one or more named cameras. The same source runs in
the app's process (teleop_app/devices/rig.py assembles its images with the arm's state
into snapshots) or behind a camera node on the bus (robograsp/nodes/camera_node.py); the
app reaches camera nodes through `RemoteCameras` (robograsp/nodes/remote_cameras.py),
itself a source.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from robograsp.geometry import FloatArray


@dataclass(frozen=True)
class CameraImage:
    """One capture. rgb: (H, W, 3) uint8; intrinsics: (3, 3) [px]; stamp: time.time() of
    the exposure [s]; extrinsics: (4, 4) camera-to-base if known; depth: (H, W) uint16
    aligned to rgb, in units of depth_scale [m]."""

    camera: str
    rgb: np.ndarray
    intrinsics: FloatArray
    stamp: float
    extrinsics: FloatArray | None = None
    depth: np.ndarray | None = None
    depth_scale: float | None = None


class CameraSource(abc.ABC):
    """Something that captures images from one or more named cameras. `start`, `capture`
    and `stop` are all called on one capturing thread (it owns any GL context)."""

    camera_names: tuple[str, ...]

    @abc.abstractmethod
    def start(self) -> None: ...

    @abc.abstractmethod
    def stop(self) -> None:
        """Release the cameras."""

    @abc.abstractmethod
    def capture(self) -> list[CameraImage]:
        """The newest images not yet returned (possibly none); may wait up to about one
        frame period."""

    # --- hooks with defaults (a camera in this process needs none of them) --------------
    def link_status(self) -> dict[str, dict[str, object]]:
        """Per remote camera: liveliness, rate and counters (empty for one in-process)."""
        return {}

    @property
    def bad_frames(self) -> int:
        """Frames refused since start (untrusted frames from the bus); 0 in-process."""
        return 0

    @property
    def last_bad_frame(self) -> str:
        """The newest refusal, "camera/<name>: <reason>", or ""."""
        return ""
