"""The MuJoCo twin as the app's robot: physics runs in its own thread, in real time.

The twin is shared with the simulated camera rig (which copies its state to render) and
the dashboard under `lock`, held only for one physics chunk or one copy. The control loop
never takes it: `command` leaves the newest target in a slot that the physics thread
applies before its next chunk, as a real arm's controller picks up the newest setpoint.
A normal-priority thread preempted while holding the lock (by a browser, say) therefore
cannot stall a real-time loop (priority inversion; docs/reliability.md).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from robograsp.errors import ConfigError
from robograsp.geometry import FloatArray
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task
from robograsp.tasks.seeding import placement_rng
from teleop_app.robots.base import Robot, RobotState, requires_connection

PHYSICS_CHUNK = 0.004  # [s] of simulation per lock hold


class SimRobot(Robot):
    """A twin of (robot, task, target) stepping in real time."""

    kind = "sim"

    def __init__(self, spec: RobotSpec, task: str, target: str | None = None, seed: int = 0,
                 scene: SceneConfig | None = None) -> None:
        super().__init__(spec)
        self.lock = threading.RLock()
        self.scene_config = scene or SceneConfig()
        self._seed = seed
        self._episode = 0
        self.twin = self._build(task, target)
        # (q, gripper) for the physics thread to apply; replaced whole, never mutated, so
        # a plain attribute store is the hand-off (atomic under the GIL).
        self._pending: tuple[FloatArray, float] | None = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self.realtime_factor = 0.0

    def _build(self, task_name: str, target: str | None) -> Twin:
        task = get_task(task_name)
        rng = placement_rng("demo", self._seed, self._episode)
        placement = task.placement(target, None, rng)
        return Twin(self.spec, task, target, placement, self.scene_config)

    # --- scene management (sim only) ----------------------------------------------------
    def reset_scene(self, task: str | None = None, target: str | None = None) -> None:
        """New seeded placement (and task/target if given); the arm returns home."""
        with self.lock:
            self._episode += 1
            task = task or self.twin.task.name
            target = target or (self.twin.target if task == self.twin.task.name else None)
            if task != self.twin.task.name or target != self.twin.target:
                self.twin = self._build(task, target)  # the camera rig closes the old one
            else:
                rng = placement_rng("demo", self._seed, self._episode)
                self.twin.reset(self.twin.task.placement(target, None, rng))
            self._pending = None  # an old target must not pull the arm off home

    # --- Robot --------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._running.is_set()

    def connect(self) -> None:
        if self._running.is_set():
            return
        self._running.set()
        self._thread = threading.Thread(target=self._physics, name="sim-physics", daemon=True)
        self._thread.start()

    def disconnect(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    @requires_connection
    def read_state(self) -> RobotState:
        with self.lock:
            return RobotState(q=self.twin.arm_qpos(), gripper=self.twin.gripper_closure(),
                              ee_pose=self.twin.ee_pose(), stamp=time.monotonic())

    @requires_connection
    def command(self, q: FloatArray, gripper: float) -> None:
        """Validated here, so a bad target raises in the caller; applied by the physics
        thread before its next chunk, which is when it would first act anyway."""
        q = self._checked_target(q)  # a copy: the caller may reuse its array
        if not np.isfinite(gripper):
            raise ConfigError(f"gripper command must be finite, got {gripper}")
        self._pending = (q, float(gripper))

    def _physics(self) -> None:
        start_wall = time.monotonic()
        start_sim = self.twin.time
        twin = self.twin
        while self._running.is_set():
            with self.lock:
                if self.twin is not twin:  # scene rebuilt or reset: restart the clock
                    twin = self.twin
                    start_wall, start_sim = time.monotonic(), twin.time
                elif twin.time < start_sim - 1e-9:
                    start_wall, start_sim = time.monotonic(), twin.time
                behind = (time.monotonic() - start_wall) - (twin.time - start_sim)
                if behind > 0.25:  # never try to catch up more than a quarter second
                    start_wall += behind - 0.25
                if behind > 0:
                    pending = self._pending
                    if pending is not None:  # the newest target, re-applied: never lost
                        twin.command(*pending)
                    twin.step(PHYSICS_CHUNK)
                elapsed = time.monotonic() - start_wall
                self.realtime_factor = (twin.time - start_sim) / elapsed if elapsed > 0 else 0
            if behind <= 0:
                time.sleep(min(-behind, PHYSICS_CHUNK))
