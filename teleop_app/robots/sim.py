"""The MuJoCo twin as the app's robot, stepping in real time in this process.

Physics is the library's one real-time loop (robograsp/sim/realtime.py, also under the
twin arm node): the twin is shared with the simulated camera rig (which copies its state
to render) and the dashboard under `lock`, held only for one physics chunk or one copy,
and `command` never takes it (the newest target waits in a slot for the next chunk).
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING

from robograsp.geometry import FloatArray
from robograsp.sim.realtime import RealtimeTwin
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task
from robograsp.tasks.seeding import placement_rng
from teleop_app.robots.base import Robot, RobotState, requires_connection

if TYPE_CHECKING:
    from teleop_app.devices import DeviceContext

PHYSICS_CHUNK = 0.004  # [s] of simulation per lock hold


class SimRobot(Robot):
    """A twin of (robot, task, target) stepping in real time."""

    kind = "sim"

    def __init__(self, spec: RobotSpec, task: str, target: str | None = None, seed: int = 0,
                 scene: SceneConfig | None = None) -> None:
        super().__init__(spec)
        self.scene_config = scene or SceneConfig()
        self._seed = seed
        self._episode = 0
        self.physics = RealtimeTwin(self._build(task, target), PHYSICS_CHUNK)

    @classmethod
    def create(cls, ctx: DeviceContext) -> SimRobot:
        return cls(ctx.spec, ctx.task, ctx.target, ctx.seed, ctx.scene)

    @property
    def lock(self) -> threading.RLock:
        return self.physics.lock

    @property
    def twin(self) -> Twin:
        return self.physics.twin

    @property
    def realtime_factor(self) -> float:
        return self.physics.realtime_factor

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
            twin = self.twin
            task = task or twin.task.name
            target = target or (twin.target if task == twin.task.name else None)
            if task != twin.task.name or target != twin.target:
                # A new model; the camera rig closes the old one.
                self.physics.replace(self._build(task, target))
            else:
                rng = placement_rng("demo", self._seed, self._episode)
                twin.reset(twin.task.placement(target, None, rng))
                self.physics.replace()

    # --- Robot --------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self.physics.running

    def connect(self) -> None:
        self.physics.start()

    def disconnect(self) -> None:
        self.physics.stop()

    @requires_connection
    def read_state(self) -> RobotState:
        with self.lock:
            twin = self.twin
            return RobotState(q=twin.arm_qpos(), gripper=twin.gripper_closure(),
                              ee_pose=twin.ee_pose(), stamp=time.monotonic())

    @requires_connection
    def command(self, q: FloatArray, gripper: float) -> None:
        self.physics.command(q, gripper)  # ConfigError here on a wrong length or NaN
