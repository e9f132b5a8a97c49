"""The MuJoCo twin as the app's robot: physics runs in its own thread, in real time.

The twin is shared with the simulated camera rig (which renders it) under `lock`; the
lock is held only for one physics chunk or one render, so neither starves the other.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from robograsp.geometry import FloatArray
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task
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
        self._q_cmd = self.twin.arm_qpos()
        self._grip_cmd = 0.0
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self.realtime_factor = 0.0

    def _build(self, task_name: str, target: str | None) -> Twin:
        task = get_task(task_name)
        rng = np.random.default_rng([self._seed, self._episode])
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
                rng = np.random.default_rng([self._seed, self._episode])
                self.twin.reset(self.twin.task.placement(target, None, rng))
            self._q_cmd = self.twin.arm_qpos()
            self._grip_cmd = 0.0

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
        q = np.asarray(q, dtype=np.float64)
        with self.lock:
            self.twin.command(q, gripper)  # validates shape and finiteness
            self._q_cmd = q.copy()
            self._grip_cmd = float(gripper)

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
                    twin.step(PHYSICS_CHUNK)
                elapsed = time.monotonic() - start_wall
                self.realtime_factor = (twin.time - start_sim) / elapsed if elapsed > 0 else 0
            if behind <= 0:
                time.sleep(min(-behind, PHYSICS_CHUNK))
