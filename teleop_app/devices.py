"""The app's devices by name: one factory over the `Robot` and `CameraRig` registries.

Each implementation registers itself by its `kind` (teleop_app/robots/, teleop_app/cameras/)
and builds itself from a `DeviceContext` (`create`); `--robot` and `--cameras` choose among
the registered kinds, and the app builds whatever was chosen without naming any. Arms and
cameras on other machines are not app devices: they run as bus nodes with their own
registry (robograsp/nodes/registry.py) and reach the app through the `zenoh` kinds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

# The implementations register on import.
import teleop_app.cameras.sim
import teleop_app.cameras.zenoh_rig
import teleop_app.robots.sim
import teleop_app.robots.zenoh_robot  # noqa: F401
from robograsp.errors import ConfigError, unknown_choice
from teleop_app.cameras.base import CameraRig
from teleop_app.robots.base import Robot

if TYPE_CHECKING:
    import zenoh

    from robograsp.bus.protocol import Keys
    from robograsp.sim.robot_spec import RobotSpec
    from robograsp.sim.scene import SceneConfig


@dataclass(frozen=True)
class DeviceContext:
    """What a device may need: the robot spec and the scene it starts in (task, target,
    seed, image size), the camera rate, and the bus (None when the app opened none)."""

    spec: RobotSpec
    task: str
    target: str | None
    seed: int
    scene: SceneConfig
    fps: float
    bus: zenoh.Session | None = None
    keys: Keys | None = None
    arm: str | None = None  # the arm node's name on the bus

    def require_bus(self, kind: str) -> tuple[zenoh.Session, Keys]:
        if self.bus is None or self.keys is None:
            raise ConfigError(f"{kind} needs the zenoh bus, which is not open")
        return self.bus, self.keys


def robot_kinds() -> tuple[str, ...]:
    return tuple(sorted(Robot.registry))


def camera_kinds() -> tuple[str, ...]:
    return tuple(sorted(CameraRig.registry))


def _cls(registry: dict[str, Any], what: str, kind: str) -> Any:
    if kind not in registry:
        raise ConfigError(unknown_choice(what, kind, tuple(registry)))
    return registry[kind]


def needs_bus(robot_kind: str, camera_kind: str) -> bool:
    return bool(_cls(Robot.registry, "robot", robot_kind).needs_bus
                or _cls(CameraRig.registry, "camera rig", camera_kind).needs_bus)


def build_robot(kind: str, ctx: DeviceContext) -> Robot:
    return _cls(Robot.registry, "robot", kind).create(ctx)  # type: ignore[no-any-return]


def build_rig(kind: str, robot: Robot, ctx: DeviceContext) -> CameraRig:
    return _cls(CameraRig.registry, "camera rig", kind).create(robot, ctx)  # type: ignore[no-any-return]
