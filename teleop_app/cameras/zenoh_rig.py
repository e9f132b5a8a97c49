"""Camera nodes on the zenoh bus as the app's camera rig.

Frames arrive on zenoh's threads and are only stored there (the newest per camera); the
rig's own thread decodes JPEG at `fps` and assembles snapshots, so a fast camera node never
costs more than one decode per camera per snapshot. Robot state and the scene fields
(grasp boxes, object poses) come from the robot's mirror twin, read at the same instant.

Any bus peer can publish on a camera key, so every frame is untrusted. On arrival (zenoh's
thread) the envelope is validated and the JPEG header checked against the declared size
and the camera's size (image_guard: no decoding, microseconds); a frame that fails is
counted and dropped and never displaces the last good one. A frame that passes but still
does not decode is counted and dropped on the rig's thread, which carries on with the next.
`bad_frames` / `last_bad_frame` and each camera's link status report them; a camera whose
last good frame is older than STALE_AFTER shows as stale, whatever else arrives.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from robograsp.bus.protocol import BusMessageError, CameraFrame, Keys
from robograsp.bus.receiver import Inbox, Presence
from robograsp.data import image_guard
from robograsp.errors import FrameError
from robograsp.geometry import FloatArray
from robograsp.nodes.camera_node import decode_jpeg
from robograsp.sim.observe import Observation, observe
from robograsp.sim.twin import Twin
from teleop_app.cameras.base import CameraRig, TwinHolder
from teleop_app.timing import FixedRate

STALE_AFTER = 1.0  # [s] without a frame: the camera shows as stale


class ZenohCameraRig(CameraRig):
    kind = "zenoh"
    needs_bus = True

    @classmethod
    def create(cls, robot: Any, ctx: Any) -> ZenohCameraRig:
        bus, keys = ctx.require_bus("--cameras zenoh")
        return cls(robot, bus, keys, ctx.fps)

    def __init__(self, robot: TwinHolder, session: zenoh.Session, keys: Keys,
                 fps: float = 10.0, cameras: tuple[str, ...] | None = None) -> None:
        super().__init__(fps)
        self.robot = robot
        self.session = session
        self.keys = keys
        self._names = cameras or robot.twin.cameras
        self._inboxes: dict[str, Inbox[CameraFrame]] = {}
        self._presence: Presence | None = None
        self._latest: Observation | None = None
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._used: dict[str, CameraFrame] = {}  # the newest frame already handled
        self._good: dict[str, CameraFrame] = {}  # the last frame that decoded
        self._good_at: dict[str, float] = {}  # its time.monotonic() [s]
        # A camera's size, fixed by its first good frame until its liveliness token goes
        # (a restarted node may change resolution); other sizes are refused meanwhile.
        self._sizes: dict[str, tuple[int, int]] = {}
        self._undecodable: dict[str, int] = {c: 0 for c in self._names}
        self._last_bad: dict[str, str] = {}
        self.last_bad_frame = ""  # the newest refusal, "camera/<name>: <reason>"

    @property
    def camera_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def bad_frames(self) -> int:
        """Frames refused since start(), all cameras: malformed envelopes, lying or
        oversized JPEG headers, wrong sizes, undecodable data. Each was dropped."""
        return sum(self._undecodable.values()) + sum(i.rejected for i in self._inboxes.values())

    def _frame(self, camera: str) -> CameraFrame | None:
        inbox = self._inboxes.get(camera)
        received = inbox.latest() if inbox is not None else None
        return received.message if received is not None else None

    def intrinsics(self, camera: str) -> FloatArray:
        frame = self._good.get(camera)
        return frame.intrinsics if frame is not None else self.robot.twin.intrinsics(camera)

    def image_size(self, camera: str) -> tuple[int, int]:
        frame = self._good.get(camera)
        if frame is not None:
            return frame.width, frame.height
        config = self.robot.twin.config  # before the first frame: the configured size
        return config.image_width, config.image_height

    def _refused(self, camera: str, reason: str) -> None:
        self._last_bad[camera] = reason
        self.last_bad_frame = f"camera/{camera}: {reason}"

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
            for camera in self._names:
                if self.keys.camera_alive(camera) == key:
                    self._sizes.pop(camera, None)

    def start(self) -> None:
        self._inboxes = {c: Inbox(self.session, self.keys.camera_frame(c), self._decoder(c))
                         for c in self._names}
        self._presence = Presence(self.session, self.keys.camera_alive_any(), self._liveliness)
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="zenoh-cameras", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for inbox in self._inboxes.values():
            inbox.close()
        if self._presence is not None:
            self._presence.close()
            self._presence = None

    def latest(self) -> Observation | None:
        return self._latest

    def _decode(self, camera: str, frame: CameraFrame) -> np.ndarray:
        where = f"frame {frame.seq}"
        if frame.encoding == "rgb8":
            return np.frombuffer(frame.data, np.uint8).reshape(frame.height, frame.width, 3)
        return decode_jpeg(frame.data, frame.width, frame.height, where=where)

    def _images(self, previous: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        images = {}
        for camera in self._names:
            frame = self._frame(camera)
            if frame is not None and frame is not self._used.get(camera):
                self._used[camera] = frame  # handled once, good or bad
                try:
                    images[camera] = self._decode(camera, frame)
                    self._good[camera], self._good_at[camera] = frame, time.monotonic()
                    self._sizes.setdefault(camera, (frame.width, frame.height))
                    continue
                except (FrameError, ValueError) as exc:  # dropped; the rig goes on
                    self._undecodable[camera] += 1
                    self._refused(camera, str(exc))
            if camera in previous:
                images[camera] = previous[camera]  # no new good frame since the last one
            else:
                w, h = self.image_size(camera)  # never a size a bad frame declared
                images[camera] = np.zeros((h, w, 3), np.uint8)
        return images

    def _run(self) -> None:
        rate = FixedRate(self.fps)
        images: dict[str, np.ndarray] = {}
        view: Twin | None = None
        source: Twin | None = None
        while self._running.is_set():
            with self.robot.lock:  # held only to copy the mirror's state
                if view is None or source is not self.robot.twin:
                    source = self.robot.twin
                    view = source.view()
                else:
                    view.copy_state_from(source)
            images = self._images(images)
            snapshot = dataclasses.replace(observe(view, render=False), images=images,
                                           timestamp=time.monotonic())
            self._latest = snapshot
            self._publish(snapshot)
            rate.sleep()

    def link_status(self) -> dict[str, dict[str, Any]]:
        out = {}
        running = self._thread is not None and self._thread.is_alive()
        for camera in self._names:
            inbox = self._inboxes.get(camera)
            alive = self._presence is not None and self._presence.alive(
                self.keys.camera_alive(camera))
            # Age of the last frame shown, not of the last one received: a peer sending
            # only bad frames leaves the camera stale.
            good_at = self._good_at.get(camera)
            age = time.monotonic() - good_at if good_at is not None else float("inf")
            rejected = inbox.rejected if inbox is not None else 0
            out[f"camera/{camera}"] = {
                "alive": alive, "ready": running and alive and age < STALE_AFTER,
                "hz": round(inbox.rate(), 1) if inbox is not None else 0.0,
                "age_ms": round(age * 1000.0, 1) if np.isfinite(age) else None,
                "rejected": rejected,
                "last_error": inbox.last_error if inbox is not None else "",
                "bad_frames": rejected + self._undecodable.get(camera, 0),
                "last_bad_frame": self._last_bad.get(camera, ""),
            }
        return out
