"""The robot interface the app drives: joint targets in, joint state out.

One base class for every arm; implementations register by name (`sim` is the MuJoCo twin,
`zenoh` the hardware bus of issue 7) and `make_robot` picks one from config. A robot takes
*joint* targets: IK runs in the app, against the robot spec, the same for every arm.
"""

from __future__ import annotations

import abc
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np

from robograsp.errors import ConfigError, RoboGraspError
from robograsp.geometry import FloatArray, Pose
from robograsp.sim.robot_spec import RobotSpec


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


F = TypeVar("F", bound=Callable[..., Any])


def requires_connection(method: F) -> F:
    @functools.wraps(method)
    def wrapper(self: "Robot", *args: Any, **kwargs: Any) -> Any:
        if not self.is_connected:
            raise DeviceNotConnectedError(
                f"{type(self).__name__}.{method.__name__}: robot is not connected")
        return method(self, *args, **kwargs)
    return wrapper  # type: ignore[return-value]


class Robot(abc.ABC):
    """An arm with a parallel gripper. Use as a context manager or connect()/disconnect()."""

    kind: ClassVar[str]
    needs_bus: ClassVar[bool] = False  # the app opens its zenoh session for this kind
    registry: ClassVar[dict[str, type["Robot"]]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if getattr(cls, "kind", None):
            Robot.registry[cls.kind] = cls

    def __init__(self, spec: RobotSpec) -> None:
        self.spec = spec

    @classmethod
    def create(cls, ctx: Any) -> "Robot":
        """Build from a `teleop_app.devices.DeviceContext` (the factory's one signature);
        every registered kind overrides it (adapters such as the loop child's need not)."""
        raise NotImplementedError(f"{cls.__name__} cannot be built by the device factory")

    def _checked_target(self, q: FloatArray) -> FloatArray:
        """A float64 copy of joint targets, or ConfigError if they are the wrong length or
        not finite: every implementation refuses them in the caller, before they leave."""
        target = np.array(q, dtype=np.float64)
        n = len(self.spec.arm_joints)
        if target.shape != (n,) or not np.all(np.isfinite(target)):
            raise ConfigError(f"arm command must be {n} finite values, got {target}")
        return target

    @property
    @abc.abstractmethod
    def is_connected(self) -> bool: ...

    @property
    def ready(self) -> bool:
        """Whether the arm is there and reporting fresh state; the control loop commands
        only a ready robot and re-seeds from its state when it becomes ready again."""
        return self.is_connected

    def link_status(self) -> dict[str, dict[str, Any]]:
        """Per remote node: liveliness, rate and counters (empty for in-process robots)."""
        return {}

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def disconnect(self) -> None: ...

    @abc.abstractmethod
    def read_state(self) -> RobotState:
        """The newest state; never blocks on the arm."""

    @abc.abstractmethod
    def command(self, q: FloatArray, gripper: float) -> None:
        """Set joint-position targets (N,) [rad] and the gripper command in [0, 1]."""

    def __enter__(self) -> "Robot":
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()
