"""The twin's cameras as a camera source, in a process of their own.

The sim arm node publishes its full qpos (SimWorld); this source builds the same seeded
scene, copies each newest qpos in and renders, so rendering never takes the arm node's
physics time. Nothing is published before the first SimWorld arrives.
"""

from __future__ import annotations

import time

import mujoco
import zenoh

from robograsp.bus.protocol import Keys, SimWorld
from robograsp.bus.receiver import Inbox
from robograsp.nodes.camera_node import CameraImage, CameraSource
from robograsp.nodes.sim_arm import SimArmConfig, build_twin
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig


class SimCameraSource(CameraSource):
    def __init__(self, session: zenoh.Session, keys: Keys, spec: RobotSpec,
                 cfg: SimArmConfig, scene: SceneConfig, arm: str | None = None) -> None:
        self.twin = build_twin(spec, cfg, scene)
        self.camera_names = self.twin.cameras
        self.mismatched = 0  # SimWorld messages of another scene (task/target/size)
        self._inbox = Inbox(session, keys.sim_world(arm or spec.name), SimWorld.decode)
        self._applied_stamp = -1.0

    def start(self) -> None:
        pass

    def stop(self) -> None:
        self._inbox.close()
        self.twin.close()

    def capture(self) -> list[CameraImage]:
        received = self._inbox.latest()
        if received is None:
            time.sleep(0.01)
            return []
        world = received.message
        twin = self.twin
        if (world.task, world.target) != (twin.task.name, twin.target) or (
                world.qpos.shape != (twin.model.nq,)):
            if world.stamp != self._applied_stamp:
                self.mismatched += 1
                self._applied_stamp = world.stamp
            return []
        self._applied_stamp = world.stamp
        twin.data.qpos[:] = world.qpos
        mujoco.mj_forward(twin.model, twin.data)
        return [CameraImage(c, twin.render(c), twin.intrinsics(c), world.stamp,
                            twin.extrinsics(c)) for c in twin.cameras]
