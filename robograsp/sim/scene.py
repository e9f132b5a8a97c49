"""Compose a twin scene: the robot's own MJCF, a table, lights, cameras and a task's objects.

The robot base frame is the world frame (origin on the table top, z up), so every pose the
twin reports is already in the frame a real arm's driver would use.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from robograsp.geometry import look_at_quat, mat_to_quat
from robograsp.sim.robot_spec import RobotSpec
from robograsp.tasks.spec import Placement, TaskSpec

FRONT_CAMERA = "front"
WRIST_CAMERA = "wrist"


@dataclass(frozen=True)
class SceneConfig:
    """Physics rate and camera set-up.

    physics_hz: simulation rate [Hz] (>= 500 for stable grasps).
    image_width / image_height: camera resolution [px].
    front_eye / front_target: front camera position and look-at point [m, base frame].
    front_fovy: vertical field of view [deg].
    msaa_samples: offscreen multisampling; 0 renders in ~4 ms a frame on CPU Mesa, 4 in ~9 ms.
    """

    physics_hz: float = 500.0
    image_width: int = 320
    image_height: int = 240
    front_eye: tuple[float, float, float] = (0.90, 0.0, 0.50)
    front_target: tuple[float, float, float] = (0.47, 0.0, 0.03)
    front_fovy: float = 55.0
    msaa_samples: int = 0

    def __post_init__(self) -> None:
        from robograsp.errors import ConfigError

        if self.physics_hz < 200:
            raise ConfigError(f"SceneConfig.physics_hz must be >= 200, got {self.physics_hz}")
        if not (16 <= self.image_width <= 4096 and 16 <= self.image_height <= 4096):
            raise ConfigError(
                f"SceneConfig image size must be 16..4096 px, got "
                f"{self.image_width}x{self.image_height}"
            )


def _xyaxes_quat(xyaxes: tuple[float, ...]) -> np.ndarray:
    x = np.asarray(xyaxes[:3], dtype=np.float64)
    x /= np.linalg.norm(x)
    y = np.asarray(xyaxes[3:], dtype=np.float64)
    y -= x * float(np.dot(x, y))
    y /= np.linalg.norm(y)
    return mat_to_quat(np.stack([x, y, np.cross(x, y)], axis=1))


def build_scene(robot: RobotSpec, task: TaskSpec, target: str | None, placement: Placement,
                config: SceneConfig) -> mujoco.MjModel:
    """Compile the scene for one target of a task; objects start at `placement`."""
    spec = mujoco.MjSpec.from_file(str(robot.mjcf))
    spec.modelname = f"{robot.name}_{task.name}"
    spec.option.timestep = 1.0 / config.physics_hz
    spec.visual.global_.offwidth = max(config.image_width, 640)
    spec.visual.global_.offheight = max(config.image_height, 480)
    spec.visual.quality.offsamples = config.msaa_samples
    spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
    world = spec.worldbody

    world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1.2, 1.0, 0.01],
                   pos=[0.3, 0.0, 0.0], rgba=[0.42, 0.40, 0.37, 1.0], friction=[1.0, 0.02, 0.001])
    # No shadows: they cost ~50 ms a frame on CPU Mesa, against ~9 ms for the rest.
    world.add_light(name="key", pos=[0.6, -0.4, 1.6], dir=[-0.1, 0.25, -1.0],
                    diffuse=[0.55, 0.55, 0.55], castshadow=False)
    world.add_light(name="fill", pos=[0.4, 0.6, 1.2], dir=[0.0, -0.4, -1.0],
                    diffuse=[0.3, 0.3, 0.3], castshadow=False)
    world.add_camera(name=FRONT_CAMERA, pos=list(config.front_eye),
                     quat=list(look_at_quat(config.front_eye, config.front_target)),
                     fovy=config.front_fovy)
    if robot.wrist_camera is not None:
        mount = robot.wrist_camera
        spec.body(mount.body).add_camera(name=WRIST_CAMERA, pos=list(mount.pos),
                                         quat=list(_xyaxes_quat(mount.xyaxes)), fovy=mount.fovy)

    for name in task.target(target).present:
        x, y = placement.positions[name]
        task.object(name).add_to(world, np.array([x, y, 0.0005]), placement.yaw(name))
    return spec.compile()
