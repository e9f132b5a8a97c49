"""The MuJoCo twin as an arm driver: the reference arm node, tested in CI.

Physics runs in real time on its own thread. Besides ArmState the node publishes the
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
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task
from robograsp.tasks.seeding import placement_rng

PHYSICS_CHUNK = 0.002  # [s] of simulation per lock hold
MAX_LAG = 0.25  # [s]: never try to catch up more than this after a stall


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
    def __init__(self, spec: RobotSpec, cfg: SimArmConfig) -> None:
        self.cfg = cfg
        self.twin = build_twin(spec, cfg)
        self.n_joints = len(spec.arm_joints)
        self.lock = threading.Lock()
        self._gripper_cmd = 0.0
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self.realtime_factor = 0.0

    def start(self) -> None:
        self._running.set()
        self._thread = threading.Thread(target=self._physics, name="sim-arm", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def read(self) -> DriverReading:
        with self.lock:
            return DriverReading(self.twin.arm_qpos(), self.twin.gripper_closure())

    def command(self, q: FloatArray, gripper: float) -> None:
        with self.lock:
            self.twin.command(q, gripper)  # raises ConfigError on a wrong shape or NaN
            self._gripper_cmd = float(gripper)

    def hold(self) -> None:
        # The commanded gripper, not the measured closure: a gripper squeezing an object
        # measures less than closed, and commanding that would drop the object.
        with self.lock:
            self.twin.command(self.twin.arm_qpos(), self._gripper_cmd)

    def world(self) -> SimWorld:
        with self.lock:
            return SimWorld(self.twin.data.qpos.copy(), self.twin.task.name, self.twin.target,
                            time.time())

    def _physics(self) -> None:
        start_wall, start_sim = time.monotonic(), self.twin.time
        while self._running.is_set():
            behind = (time.monotonic() - start_wall) - (self.twin.time - start_sim)
            if behind > MAX_LAG:
                start_wall += behind - MAX_LAG
            if behind > 0:
                with self.lock:
                    self.twin.step(PHYSICS_CHUNK)
            else:
                time.sleep(min(-behind, PHYSICS_CHUNK))
            elapsed = time.monotonic() - start_wall
            self.realtime_factor = (self.twin.time - start_sim) / elapsed if elapsed else 0.0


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
