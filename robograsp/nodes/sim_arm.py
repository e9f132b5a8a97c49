"""The MuJoCo twin as an arm driver: the reference arm node, tested in CI.

Physics runs in real time on its own thread (robograsp/sim/realtime.py). Besides ArmState the node publishes the
twin's full qpos (SimWorld) so that the sim camera node, in another process, renders the
same scene, objects included.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import zenoh

from robograsp.bus.protocol import Keys, SimWorld
from robograsp.geometry import FloatArray
from robograsp.nodes.arm_node import ArmDriver, DriverReading
from robograsp.sim.realtime import RealtimeTwin
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task
from robograsp.tasks.seeding import placement_rng

PHYSICS_CHUNK = 0.002  # [s] of simulation per lock hold


@dataclass(frozen=True)
class SimArmConfig:
    task: str
    target: str | None = None
    seed: int = 0
    world_hz: float = 30.0  # SimWorld rate [Hz]


def build_twin(spec: RobotSpec, cfg: SimArmConfig, scene: SceneConfig | None = None) -> Twin:
    """The seeded scene of (task, target, seed): the arm node and the sim camera node build
    the same model from the same arguments."""
    task = get_task(cfg.task)
    rng = placement_rng("demo", cfg.seed, 0)
    return Twin(spec, task, cfg.target, task.placement(cfg.target, None, rng), scene)


class SimArmDriver(ArmDriver):
    """The twin behind an arm node; physics is the library's one real-time loop
    (robograsp/sim/realtime.py), as under the app's in-process robot."""

    def __init__(self, spec: RobotSpec, cfg: SimArmConfig) -> None:
        self.cfg = cfg
        self.physics = RealtimeTwin(build_twin(spec, cfg), PHYSICS_CHUNK)
        self.n_joints = len(spec.arm_joints)

    @property
    def twin(self) -> Twin:
        return self.physics.twin

    @property
    def lock(self) -> threading.RLock:
        return self.physics.lock

    @property
    def realtime_factor(self) -> float:
        return self.physics.realtime_factor

    def start(self) -> None:
        self.physics.start()

    def stop(self) -> None:
        self.physics.stop()

    def read(self) -> DriverReading:
        with self.lock:
            return DriverReading(self.twin.arm_qpos(), self.twin.gripper_closure())

    def command(self, q: FloatArray, gripper: float) -> None:
        self.physics.command(q, gripper)  # raises ConfigError on a wrong shape or NaN

    def hold(self) -> None:
        # The commanded gripper, not the measured closure: a gripper squeezing an object
        # measures less than closed, and commanding that would drop the object.
        with self.lock:
            q = self.twin.arm_qpos()
        self.physics.command(q, self.physics.gripper_command)

    def bus_extras(self, session: zenoh.Session, keys: Keys, arm: str) -> WorldPublisher:
        return WorldPublisher(session, keys, arm, self)

    def world(self) -> SimWorld:
        with self.lock:
            return SimWorld(self.twin.data.qpos.copy(), self.twin.task.name, self.twin.target,
                            time.time())


class WorldPublisher:
    """Publishes the twin's SimWorld at `world_hz`; called after each state publication."""

    def __init__(self, session: zenoh.Session, keys: Keys, arm: str,
                 driver: SimArmDriver) -> None:
        self.driver = driver
        self._pub = session.declare_publisher(keys.sim_world(arm))
        self._period = 1.0 / driver.cfg.world_hz
        self._next = 0.0

    def __call__(self) -> None:
        now = time.monotonic()
        if now >= self._next:
            self._next = now + self._period
            self._pub.put(self.driver.world().encode())
