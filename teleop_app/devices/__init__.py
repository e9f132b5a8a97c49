"""The app's devices by name: `--robot` and `--cameras` are names in the one hardware
registry (robograsp/hardware/registry.py), which the nodes' `--driver` and `--source` use
too. The chosen driver is wrapped in the app's one arm adapter (`robot.py`: `Robot`) and
the chosen source in its one camera adapter (`rig.py`: `CameraRig`); the app builds
whatever was chosen without naming any.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from robograsp.hardware import registry
from robograsp.hardware.sim_arm import SimArmConfig, build_twin
from teleop_app.devices.rig import CameraRig
from teleop_app.devices.robot import Robot

if TYPE_CHECKING:
    import zenoh

    from robograsp.bus.protocol import Keys
    from robograsp.sim.robot_spec import RobotSpec
    from robograsp.sim.scene import SceneConfig

# The twin beside the app's threads: longer physics chunks than in a node of its own
# (fewer lock holds for the control loop, cameras and 3D view to meet) [s].
APP_PHYSICS_CHUNK = 0.004


@dataclass(frozen=True)
class DeviceContext:
    """What the app's devices may need: the robot spec and the scene it starts in (task,
    target, seed, image size), the camera rate, the bus (None when the app opened none),
    and any `--device-option KEY=VALUE` for the driver and the source."""

    spec: RobotSpec
    task: str
    target: str | None
    seed: int
    scene: SceneConfig
    fps: float
    bus: zenoh.Session | None = None
    keys: Keys | None = None
    arm: str | None = None  # the arm node's name on the bus
    options: tuple[tuple[str, str], ...] = ()

    def hardware(self, follow: Any = None, **extra: Any) -> registry.DeviceContext:
        options = {"task": self.task, "target": self.target, "seed": self.seed,
                   "width": self.scene.image_width, "height": self.scene.image_height,
                   "arm": self.arm, **extra, **dict(self.options)}
        return registry.DeviceContext(self.spec, self.bus, self.keys, options, follow)


def robot_kinds() -> tuple[str, ...]:
    return registry.arm_driver_names()


def camera_kinds() -> tuple[str, ...]:
    return registry.camera_source_names()


def needs_bus(robot_kind: str, camera_kind: str) -> bool:
    return registry.arm_needs_bus(robot_kind) or registry.camera_needs_bus(camera_kind)


def build_robot(kind: str, ctx: DeviceContext) -> Robot:
    driver = registry.build_arm_driver(kind, ctx.hardware(chunk=APP_PHYSICS_CHUNK))

    def scene() -> Any:  # for a driver that keeps no twin: the task scene, as a mirror
        return build_twin(ctx.spec, SimArmConfig(ctx.task, ctx.target, ctx.seed), ctx.scene)

    return Robot(ctx.spec, driver, kind, scene)


def build_rig(kind: str, robot: Robot, ctx: DeviceContext) -> CameraRig:
    source = registry.build_camera_source(kind, ctx.hardware(follow=robot))
    return CameraRig(source, robot, kind, ctx.fps)


def sim_robot(spec: RobotSpec, task: str, target: str | None = None, seed: int = 0,
              scene: SceneConfig | None = None) -> Robot:
    """The twin as the app's robot, as `--robot sim` builds it (for scripts and tests)."""
    from robograsp.hardware.sim_arm import SimArmDriver

    driver = SimArmDriver(spec, SimArmConfig(task, target, seed, chunk=APP_PHYSICS_CHUNK), scene)
    return Robot(spec, driver, "sim")
