"""The app's cameras: any camera source (robograsp/hardware/), captured in this process.

`CameraRig` is not a kind of device but the one adapter between a source and the app: the
twin's cameras (`sim`), camera nodes on the bus (`zenoh`, itself a source:
robograsp/nodes/remote_cameras.py), a RealSense and a lab's own source all arrive as a
`CameraSource`. On its own thread, at `fps`, the rig copies the arm's scene (state, grasp
boxes, object poses: robograsp.sim.observe) and then captures, so each *snapshot* holds one
image per camera (the newest, or the last one while a camera has nothing new) and the arm
as it was just before. Listeners (the recorder, the dashboard, the detector, the headset
video) are called on the rig's thread with each snapshot and must return quickly.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from robograsp.geometry import FloatArray
from robograsp.hardware.arm import TwinHolder
from robograsp.hardware.camera import CameraImage, CameraSource
from robograsp.sim.observe import Observation, observe
from robograsp.sim.twin import Twin
from teleop_app.devices.robot import DeviceNotConnectedError
from teleop_app.timing import FixedRate

SnapshotListener = Callable[[Observation], None]
SYNC_WAIT = 0.5  # [periods] a snapshot waits at most this long for a camera's new frame


class CameraRig:
    """kind: the source's registered name (`--cameras`); robot: the arm's scene."""

    def __init__(self, source: CameraSource, robot: TwinHolder, kind: str,
                 fps: float = 10.0) -> None:
        self.source = source
        self.robot = robot
        self.kind = kind
        self.fps = fps
        self._listeners: list[SnapshotListener] = []
        self._newest: dict[str, CameraImage] = {}  # per camera, the last good image
        # Per camera: snapshots that reused its previous image (nothing new had arrived
        # since the last snapshot): a camera slower than --fps, or frames lost on the way.
        self.repeats: dict[str, int] = {}
        self._received: dict[str, int] = {}  # per camera, images captured since start
        self._used: dict[str, int] = {}  # ... and that count at its last snapshot
        self._latest: Observation | None = None
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self.capture_ms = 0.0  # the last capture (a sim source: its render)

    def add_listener(self, listener: SnapshotListener) -> None:
        self._listeners.append(listener)

    @property
    def camera_names(self) -> tuple[str, ...]:
        return self.source.camera_names

    def intrinsics(self, camera: str) -> FloatArray:
        """(3, 3) [px]: the camera's own, from its newest image; before its first image the
        scene's camera of that name, if the scene has one."""
        image = self._newest.get(camera)
        if image is not None:
            return image.intrinsics
        if camera in self.robot.twin.cameras:
            return self.robot.twin.intrinsics(camera)
        raise DeviceNotConnectedError(f"camera {camera!r} has sent no image yet, so its "
                                      "intrinsics are unknown: check its node or cable")

    def image_size(self, camera: str) -> tuple[int, int]:
        """(width, height) [px] of `camera`'s images (before its first: the scene's)."""
        image = self._newest.get(camera)
        if image is not None:
            return image.rgb.shape[1], image.rgb.shape[0]
        config = self.robot.twin.config
        return config.image_width, config.image_height

    def link_status(self) -> dict[str, dict[str, Any]]:
        """Per remote camera: liveliness, rate and counters (empty for sources in-process);
        a camera whose rig thread died is never ready."""
        status = self.source.link_status()
        if not self.running:
            for entry in status.values():
                entry["ready"] = False
        return status

    @property
    def bad_frames(self) -> int:
        return self.source.bad_frames

    @property
    def last_bad_frame(self) -> str:
        return self.source.last_bad_frame

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        self._running.set()
        self._thread = threading.Thread(target=self._run, name=f"cameras-{self.kind}",
                                        daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None

    def latest(self) -> Observation | None:
        """The newest snapshot, or None before the first one."""
        return self._latest

    def _images(self, extrinsics: dict[str, FloatArray]) -> tuple[dict[str, np.ndarray],
                                                                  dict[str, FloatArray]]:
        images, poses = {}, {}
        for camera in self.camera_names:
            image = self._newest.get(camera)
            if image is None:  # nothing yet: black, at the size the scene is configured for
                w, h = self.image_size(camera)
                images[camera] = np.zeros((h, w, 3), np.uint8)
            else:
                images[camera] = image.rgb
                count = self._received.get(camera, 0)
                if self._used.get(camera) == count:
                    self.repeats[camera] = self.repeats.get(camera, 0) + 1
                self._used[camera] = count
            known = image.extrinsics if image is not None else None
            poses[camera] = known if known is not None else extrinsics.get(camera, np.eye(4))
        return images, poses

    def _run(self) -> None:
        # Start, capture and stop on this thread: it owns any GL context (the twin's).
        self.source.start()
        try:
            self._loop()
        finally:
            self.source.stop()

    def _copy_scene(self, view: Twin | None, scene: Twin | None) -> tuple[Twin, Twin]:
        with self.robot.lock:  # held only to copy the state
            if view is None or scene is not self.robot.twin:
                if view is not None:
                    view.close()
                scene = self.robot.twin  # a new task's model: a view of it
                view = scene.view()
            else:
                view.copy_state_from(scene)
        return view, scene

    def _capture(self) -> None:
        for image in self.source.capture():
            self._newest[image.camera] = image
            self._received[image.camera] = self._received.get(image.camera, 0) + 1

    def _stragglers(self) -> bool:
        """Whether a camera that has delivered before has nothing new since its last
        snapshot (remote cameras arrive one after another within a frame period)."""
        return any(self._received.get(c, 0) == self._used.get(c, -1)
                   for c in self.camera_names if c in self._received)

    def _loop(self) -> None:
        rate = FixedRate(self.fps)
        view: Twin | None = None
        scene: Twin | None = None
        while self._running.is_set():
            view, scene = self._copy_scene(view, scene)
            stamp = t0 = time.monotonic()
            self._capture()
            # Cameras not yet in: wait for them, up to half a period, so that a snapshot
            # holds each camera's new frame instead of repeating its last one (a camera
            # node publishes its cameras in turn, and its clock is not the rig's). The
            # arm's state is then read again, at the frames' time.
            deadline = t0 + SYNC_WAIT * rate.period
            waited = False
            while self._stragglers() and time.monotonic() < deadline:
                time.sleep(0.001)
                self._capture()
                waited = True
            if waited:
                view, scene = self._copy_scene(view, scene)
                stamp = time.monotonic()
            self.capture_ms = (time.monotonic() - t0) * 1000.0
            state = observe(view, render=False)
            images, extrinsics = self._images(state.extrinsics)
            snapshot = dataclasses.replace(state, images=images, extrinsics=extrinsics,
                                           timestamp=stamp)
            self._latest = snapshot
            for listener in self._listeners:
                listener(snapshot)
            rate.sleep()
        if view is not None:
            view.close()
