"""The MuJoCo twin as an arm driver: `teleop-app --sim`'s arm, and the reference arm node.

Physics runs in real time on its own thread (robograsp/sim/realtime.py, the one real-time
physics loop). The same driver is the app's arm in-process and the arm behind
`robograsp arm-node --sim`; as a node it also publishes the twin's full qpos (SimWorld) so
that the sim camera node, in another process, renders the same scene, objects included.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import zenoh

from robograsp.bus.protocol import Keys, SimWorld
from robograsp.errors import ConfigError
from robograsp.geometry import FloatArray
from robograsp.hardware.arm import ArmDriver, DriverReading, TwinHolder
from robograsp.sim.realtime import RealtimeTwin
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task
from robograsp.tasks.seeding import draw_scene
from robograsp.tasks.spec import Placement, TaskSpec


@dataclass(frozen=True)
class SimArmConfig:
    """task, target, seed: the seeded scene (episode i draws the `demo` stream's i-th
    placement); world_hz: SimWorld rate as a node [Hz]; chunk: simulated time per physics
    lock hold [s] (shorter in a node of its own, longer beside the app's threads)."""

    task: str
    target: str | None = None
    seed: int = 0
    world_hz: float = 30.0
    chunk: float = 0.002

    def __post_init__(self) -> None:
        get_task(self.task)  # ConfigError naming the valid tasks
        if not 1.0 <= self.world_hz <= 240.0:
            raise ConfigError(f"world_hz must be 1..240 Hz, got {self.world_hz}")


def build_twin(spec: RobotSpec, cfg: SimArmConfig, scene: SceneConfig | None = None,
               episode: int = 0, task: str | None = None, target: str | None = None) -> Twin:
    """The seeded scene of (task, target, seed, episode): the arm, the app's mirror of a
    remote twin and the sim camera node build the same model from the same arguments."""
    task_spec = get_task(task or cfg.task)
    target = task_spec.target(target if task is not None else cfg.target).name
    return Twin(spec, task_spec, target, _draw(task_spec, cfg.seed, episode, target), scene)


def _draw(task: TaskSpec, seed: int, episode: int, target: str) -> Placement:
    # The demo stream, as `robograsp collect` draws it: the target's layouts in turn.
    return draw_scene(task, "demo", seed, episode, target).placement


class SimArmDriver(ArmDriver):
    """The twin as an arm. Its twin and lock are the scene the app's cameras render and its
    3D view shows (`scene()`); `reset_scene` draws the next seeded placement."""

    def __init__(self, spec: RobotSpec, cfg: SimArmConfig,
                 scene: SceneConfig | None = None) -> None:
        self.cfg = cfg
        self.spec = spec
        self.scene_config = scene or SceneConfig()
        self._episode = 0
        self.physics = RealtimeTwin(build_twin(spec, cfg, self.scene_config), cfg.chunk)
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

    def scene(self) -> TwinHolder:
        return self

    @property
    def running(self) -> bool:
        return self.physics.running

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

    def reset_scene(self, task: str | None = None, target: str | None = None) -> bool:
        """The next seeded placement (and a new task or target if given); the arm returns
        home and a pending target is dropped."""
        with self.lock:
            self._episode += 1
            twin = self.twin
            task = task or twin.task.name
            target = target or (twin.target if task == twin.task.name else None)
            if task != twin.task.name or target != twin.target:
                # A new model; whoever renders the old one closes it on its own thread.
                self.physics.replace(build_twin(self.spec, self.cfg, self.scene_config,
                                                self._episode, task, target))
            else:
                twin.reset(_draw(twin.task, self.cfg.seed, self._episode, target))
                self.physics.replace()
        return True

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
