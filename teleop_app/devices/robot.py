"""The app's arm: any arm driver (robograsp/hardware/), run in this process.

`Robot` is not a kind of device but the one adapter between a driver and the app: the twin
(`sim`), a remote arm node (`zenoh`, itself a driver: robograsp/nodes/remote_arm.py) and a
lab's own driver all arrive as an `ArmDriver`. The adapter adds what the app needs on top
of joint positions: the tool pose (forward kinematics against the robot spec), a scene
under a lock for the cameras, the 3D view and the recorder (the driver's own twin or
mirror, or else a mirror kept here), and targets checked in the caller before they leave.
IK runs in the app, against the robot spec, the same for every arm.
"""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

import numpy as np

from robograsp.errors import ConfigError, RoboGraspError
from robograsp.geometry import FloatArray, Pose
from robograsp.hardware.arm import ArmDriver, TwinHolder
from robograsp.hardware.mirror import ArmMirror
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.twin import Twin


class DeviceNotConnectedError(RoboGraspError):
    """A robot or camera was used before connect() or after disconnect()."""


@dataclass(frozen=True)
class RobotState:
    """What an arm reports. q: (N,) joint positions [rad]; gripper: closure 0 open..1 closed;
    ee_pose: tool pose in the base frame; stamp: time.monotonic() of the reading [s]."""

    q: FloatArray
    gripper: float
    ee_pose: Pose
    stamp: float
    faults: tuple[str, ...] = ()


class ArmPort(Protocol):
    """What the control loop needs of an arm: the `Robot` here, or the loop child's view
    of it through shared memory (control/loop_child.py)."""

    spec: RobotSpec

    @property
    def ready(self) -> bool: ...

    def read_state(self) -> RobotState: ...

    def command(self, q: FloatArray, gripper: float) -> None: ...


F = TypeVar("F", bound=Callable[..., Any])


def requires_connection(method: F) -> F:
    @functools.wraps(method)
    def wrapper(self: Robot, *args: Any, **kwargs: Any) -> Any:
        if not self.is_connected:
            raise DeviceNotConnectedError(
                f"{type(self).__name__}.{method.__name__}: robot is not connected")
        return method(self, *args, **kwargs)
    return wrapper  # type: ignore[return-value]


def checked_target(spec: RobotSpec, q: FloatArray, gripper: float) -> FloatArray:
    """A float64 copy of joint targets, or ConfigError if they are the wrong length or not
    finite: every arm refuses them in the caller, before they leave."""
    target = np.array(q, dtype=np.float64)
    n = len(spec.arm_joints)
    if target.shape != (n,) or not np.all(np.isfinite(target)):
        raise ConfigError(f"arm command must be {n} finite values, got {target}")
    if not np.isfinite(gripper):
        raise ConfigError(f"gripper command must be finite, got {gripper}")
    return target


class Robot:
    """An arm with a parallel gripper. Use as a context manager or connect()/disconnect().

    kind: the driver's registered name (`--robot`); scene: the twin to show when the
    driver keeps none (built from the task, used as a mirror of the measured joints)."""

    def __init__(self, spec: RobotSpec, driver: ArmDriver, kind: str,
                 scene: Callable[[], Twin] | None = None) -> None:
        if driver.n_joints != len(spec.arm_joints):
            raise ConfigError(f"--robot {kind}: the driver has {driver.n_joints} joints, the "
                              f"robot spec {spec.name!r} {len(spec.arm_joints)}")
        self.spec = spec
        self.driver = driver
        self.kind = kind
        holder = driver.scene()
        if holder is None and scene is None:
            raise ConfigError(f"--robot {kind}: the driver keeps no scene; give one to mirror")
        self._mirror = ArmMirror(spec, scene()) if holder is None and scene else None
        self._scene: TwinHolder = holder if holder is not None else self._mirror  # type: ignore[assignment]
        self._connected = False

    # --- the scene ----------------------------------------------------------------------
    @property
    def lock(self) -> threading.RLock:
        return self._scene.lock

    @property
    def twin(self) -> Twin:
        return self._scene.twin

    def reset_scene(self, task: str | None = None, target: str | None = None) -> None:
        """A new episode's scene: the twin draws its next seeded placement (and task or
        target if given); a physical scene is the operator's to reset, and a new task then
        means restarting the app with it."""
        if self.driver.reset_scene(task, target):
            return
        twin = self.twin
        if (task or twin.task.name) != twin.task.name or (target or twin.target) != twin.target:
            raise ConfigError(f"--robot {self.kind} runs {twin.task.name}/{twin.target}; "
                              f"restart teleop-app with --task to change the task")

    # --- the arm ------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def ready(self) -> bool:
        """Whether the arm is there and reporting fresh state; the control loop commands
        only a ready robot and re-seeds from its state when it becomes ready again."""
        return self._connected and self.driver.ready

    @property
    def realtime_factor(self) -> float:
        return self.driver.realtime_factor

    def link_status(self) -> dict[str, dict[str, Any]]:
        """Per remote node: liveliness, rate and counters (empty for arms in-process)."""
        return self.driver.link_status()

    def connect(self) -> None:
        if not self._connected:
            self.driver.start()
            self._connected = True

    def disconnect(self) -> None:
        if self._connected:
            self._connected = False
            self.driver.stop()

    @requires_connection
    def read_state(self) -> RobotState:
        """The newest state; never blocks on the arm. The tool pose is the scene's: read
        under the same lock hold as the joints where the driver keeps the scene (the twin:
        both from one physics state), and from the mirror once the joints are set into it
        otherwise (the driver's read, which may wait on a vendor SDK, holds no lock)."""
        if self._mirror is None:
            with self.lock:
                reading = self.driver.read()
                ee = self.twin.ee_pose()
        else:
            reading = self.driver.read()
            with self.lock:
                self._mirror.follow(reading.q, reading.gripper)
                ee = self.twin.ee_pose()
        stamp = reading.stamp if reading.stamp is not None else time.monotonic()
        return RobotState(q=np.asarray(reading.q, np.float64), gripper=float(reading.gripper),
                          ee_pose=ee, stamp=stamp, faults=reading.faults)

    @requires_connection
    def command(self, q: FloatArray, gripper: float) -> None:
        """Set joint-position targets (N,) [rad] and the gripper command in [0, 1]; a wrong
        length or a NaN raises ConfigError here, in the caller."""
        self.driver.command(checked_target(self.spec, q, gripper), float(gripper))

    def __enter__(self) -> Robot:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()
