"""The twin's cameras as a rig: renders every camera of a twin at `fps` (the SimRobot's, or
the mirror of a remote arm for a preview without camera nodes)."""

from __future__ import annotations

import threading
import time
from typing import Any

from robograsp.geometry import FloatArray
from robograsp.sim.observe import Observation, observe
from robograsp.sim.twin import Twin
from teleop_app.cameras.base import CameraRig, TwinHolder
from teleop_app.timing import FixedRate


class SimCameraRig(CameraRig):
    kind = "sim"

    @classmethod
    def create(cls, robot: Any, ctx: Any) -> SimCameraRig:
        return cls(robot, ctx.fps)

    def __init__(self, robot: TwinHolder, fps: float = 10.0) -> None:
        super().__init__(fps)
        self.robot = robot
        self._latest: Observation | None = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self.render_ms = 0.0

    @property
    def camera_names(self) -> tuple[str, ...]:
        return self.robot.twin.cameras

    def intrinsics(self, camera: str) -> FloatArray:
        return self.robot.twin.intrinsics(camera)

    def image_size(self, camera: str) -> tuple[int, int]:
        config = self.robot.twin.config
        return config.image_width, config.image_height

    def start(self) -> None:
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="sim-cameras", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def latest(self) -> Observation | None:
        return self._latest

    def _run(self) -> None:
        # The OpenGL context lives on this thread: every render, and closing a renderer
        # of a twin the robot replaced, happens here.
        rate = FixedRate(self.fps)
        source: Twin | None = None
        view: Twin | None = None
        while self._running.is_set():
            t0 = time.monotonic()
            with self.robot.lock:  # held only to copy the state
                if view is None or source is not self.robot.twin:
                    if view is not None:
                        view.close()
                    source = self.robot.twin
                    view = source.view()
                else:
                    view.copy_state_from(source)
            snapshot = observe(view, render=True)
            self.render_ms = (time.monotonic() - t0) * 1000.0
            self._latest = snapshot
            self._publish(snapshot)
            rate.sleep()
        if view is not None:
            view.close()
