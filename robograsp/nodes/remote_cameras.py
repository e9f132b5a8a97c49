"""Camera nodes on the bus as a camera source: the app's side of the bus adapter.

`CameraNode` (camera_node.py) puts any source on the bus; `RemoteCameras` takes its frames
off again, so the app records remote cameras through the same `CameraSource` interface as
one in its own process. Frames arrive on zenoh's threads and are only stored there (the
newest per camera); `capture` decodes on the capturing thread, so a fast camera node never
costs more than one decode per camera per capture.

Any bus peer can publish on a camera key, so every frame is untrusted. On arrival (zenoh's
thread) the envelope is validated and the JPEG header checked against the declared size
and the camera's size (image_guard: no decoding, microseconds); a frame that fails is
counted and dropped and never displaces the last good one. A frame that passes but still
does not decode is counted and dropped on the capturing thread, which carries on.
`bad_frames` / `last_bad_frame` and each camera's link status report them; a camera whose
last good frame is older than STALE_AFTER shows as stale, whatever else arrives.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import zenoh

from robograsp.bus.protocol import BusMessageError, CameraFrame, Keys
from robograsp.bus.receiver import Inbox, Presence
from robograsp.data import image_guard
from robograsp.errors import FrameError
from robograsp.hardware.camera import CameraImage, CameraSource
from robograsp.nodes.camera_node import decode_jpeg

STALE_AFTER = 1.0  # [s] without a frame: the camera shows as stale


class RemoteCameras(CameraSource):
    def __init__(self, session: zenoh.Session, keys: Keys, cameras: tuple[str, ...]) -> None:
        self.session = session
        self.keys = keys
        self.camera_names = cameras
        self._inboxes: dict[str, Inbox[CameraFrame]] = {}
        self._presence: Presence | None = None
        self._used: dict[str, CameraFrame] = {}  # the newest frame already handled
        self._good_at: dict[str, float] = {}  # time.monotonic() of the last good frame [s]
        # A camera's size, fixed by its first good frame until its liveliness token goes
        # (a restarted node may change resolution); other sizes are refused meanwhile.
        self._sizes: dict[str, tuple[int, int]] = {}
        self._undecodable: dict[str, int] = {c: 0 for c in cameras}
        self._last_bad: dict[str, str] = {}
        self._last_bad_frame = ""
        self._started = False

    @property
    def bad_frames(self) -> int:
        """Frames refused since start(), all cameras: malformed envelopes, lying or
        oversized JPEG headers, wrong sizes, undecodable data. Each was dropped."""
        return sum(self._undecodable.values()) + sum(i.rejected for i in self._inboxes.values())

    @property
    def last_bad_frame(self) -> str:
        return self._last_bad_frame

    def _refused(self, camera: str, reason: str) -> None:
        self._last_bad[camera] = reason
        self._last_bad_frame = f"camera/{camera}: {reason}"

    def _admit(self, camera: str, frame: CameraFrame) -> None:
        """The checks made before a frame may become the newest (no decoding)."""
        where = f"frame {frame.seq}"
        if frame.encoding == "jpeg":
            image_guard.check_jpeg(frame.data, frame.width, frame.height, where=where)
        elif frame.encoding != "rgb8":  # its length was checked with the envelope
            raise FrameError(where, f"is {frame.encoding}, not a colour encoding")
        size = self._sizes.get(camera)
        if size is not None and (frame.width, frame.height) != size:
            raise FrameError(where, f"is {frame.width}x{frame.height}; this camera streams "
                                    f"{size[0]}x{size[1]}")

    def _decoder(self, camera: str) -> Callable[[bytes], CameraFrame]:
        def decode(raw: bytes) -> CameraFrame:
            try:
                frame = CameraFrame.decode(raw)
                self._admit(camera, frame)
            except (BusMessageError, FrameError, ValueError, TypeError) as exc:
                self._refused(camera, str(exc))
                raise BusMessageError(str(exc)) from exc  # the inbox counts and drops it
            return frame
        return decode

    def _liveliness(self, key: str, alive: bool) -> None:
        if not alive:  # its node is gone: the next one may stream another resolution
            for camera in self.camera_names:
                if self.keys.camera_alive(camera) == key:
                    self._sizes.pop(camera, None)

    def start(self) -> None:
        self._inboxes = {c: Inbox(self.session, self.keys.camera_frame(c), self._decoder(c))
                         for c in self.camera_names}
        self._presence = Presence(self.session, self.keys.camera_alive_any(), self._liveliness)
        self._started = True

    def stop(self) -> None:
        self._started = False
        for inbox in self._inboxes.values():
            inbox.close()
        if self._presence is not None:
            self._presence.close()
            self._presence = None

    def _frame(self, camera: str) -> CameraFrame | None:
        inbox = self._inboxes.get(camera)
        received = inbox.latest() if inbox is not None else None
        return received.message if received is not None else None

    def _decode(self, frame: CameraFrame) -> np.ndarray:
        if frame.encoding == "rgb8":
            return np.frombuffer(frame.data, np.uint8).reshape(frame.height, frame.width, 3)
        return decode_jpeg(frame.data, frame.width, frame.height, where=f"frame {frame.seq}")

    def capture(self) -> list[CameraImage]:
        images = []
        for camera in self.camera_names:
            frame = self._frame(camera)
            if frame is None or frame is self._used.get(camera):
                continue
            self._used[camera] = frame  # handled once, good or bad
            try:
                rgb = self._decode(frame)
            except (FrameError, ValueError) as exc:  # dropped; the capture goes on
                self._undecodable[camera] += 1
                self._refused(camera, str(exc))
                continue
            self._good_at[camera] = time.monotonic()
            self._sizes.setdefault(camera, (frame.width, frame.height))
            images.append(CameraImage(camera, rgb, frame.intrinsics, frame.stamp,
                                      frame.extrinsics))
        return images

    def link_status(self) -> dict[str, dict[str, object]]:
        out: dict[str, dict[str, object]] = {}
        for camera in self.camera_names:
            inbox = self._inboxes.get(camera)
            alive = self._presence is not None and self._presence.alive(
                self.keys.camera_alive(camera))
            # Age of the last frame shown, not of the last one received: a peer sending
            # only bad frames leaves the camera stale.
            good_at = self._good_at.get(camera)
            age = time.monotonic() - good_at if good_at is not None else float("inf")
            rejected = inbox.rejected if inbox is not None else 0
            out[f"camera/{camera}"] = {
                "alive": alive, "ready": self._started and alive and age < STALE_AFTER,
                "hz": round(inbox.rate(), 1) if inbox is not None else 0.0,
                "age_ms": round(age * 1000.0, 1) if np.isfinite(age) else None,
                "rejected": rejected,
                "last_error": inbox.last_error if inbox is not None else "",
                "bad_frames": rejected + self._undecodable.get(camera, 0),
                "last_bad_frame": self._last_bad.get(camera, ""),
            }
        return out
