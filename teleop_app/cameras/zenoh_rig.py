"""Camera nodes on the zenoh bus as the app's camera rig.

Frames arrive on zenoh's threads and are only stored there (the newest per camera); the
rig's own thread decodes JPEG at `fps` and assembles snapshots, so a fast camera node never
costs more than one decode per camera per snapshot. Robot state and the scene fields
(grasp boxes, object poses) come from the robot's mirror twin, read at the same instant.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Any

import numpy as np
import zenoh

from robograsp.bus.protocol import CameraFrame, Keys
from robograsp.bus.receiver import Inbox, Presence
from robograsp.geometry import FloatArray
from robograsp.nodes.camera_node import decode_jpeg
from robograsp.sim.observe import Observation, observe
from robograsp.sim.twin import Twin
from teleop_app.cameras.base import CameraRig, TwinHolder
from teleop_app.timing import FixedRate

STALE_AFTER = 1.0  # [s] without a frame: the camera shows as stale


class ZenohCameraRig(CameraRig):
    kind = "zenoh"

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
        self._used_seq: dict[str, int] = {}
        self.decode_errors = 0

    @property
    def camera_names(self) -> tuple[str, ...]:
        return self._names

    def _frame(self, camera: str) -> CameraFrame | None:
        inbox = self._inboxes.get(camera)
        received = inbox.latest() if inbox is not None else None
        return received.message if received is not None else None

    def intrinsics(self, camera: str) -> FloatArray:
        frame = self._frame(camera)
        return frame.intrinsics if frame is not None else self.robot.twin.intrinsics(camera)

    def image_size(self, camera: str) -> tuple[int, int]:
        frame = self._frame(camera)
        if frame is not None:
            return frame.width, frame.height
        config = self.robot.twin.config  # before the first frame: the configured size
        return config.image_width, config.image_height

    def start(self) -> None:
        self._inboxes = {c: Inbox(self.session, self.keys.camera_frame(c), CameraFrame.decode)
                         for c in self._names}
        self._presence = Presence(self.session, self.keys.camera_alive_any())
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

    def _images(self, previous: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        images = {}
        for camera in self._names:
            frame = self._frame(camera)
            if frame is None or frame.encoding != "jpeg":
                w, h = self.image_size(camera)
                images[camera] = previous.get(camera, np.zeros((h, w, 3), np.uint8))
                continue
            if self._used_seq.get(camera) == frame.seq and camera in previous:
                images[camera] = previous[camera]  # no new frame since the last snapshot
                continue
            try:
                images[camera] = decode_jpeg(frame.data)
                self._used_seq[camera] = frame.seq
            except ValueError:
                self.decode_errors += 1
                images[camera] = previous.get(camera, np.zeros((frame.height, frame.width, 3),
                                                               np.uint8))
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
        for camera in self._names:
            inbox = self._inboxes.get(camera)
            alive = self._presence is not None and self._presence.alive(
                self.keys.camera_alive(camera))
            age = inbox.age() if inbox is not None else float("inf")
            out[f"camera/{camera}"] = {
                "alive": alive, "ready": alive and age < STALE_AFTER,
                "hz": round(inbox.rate(), 1) if inbox is not None else 0.0,
                "age_ms": round(age * 1000.0, 1) if np.isfinite(age) else None,
                "rejected": inbox.rejected if inbox is not None else 0,
                "last_error": inbox.last_error if inbox is not None else "",
            }
        return out
