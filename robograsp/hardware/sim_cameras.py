"""The twin's cameras as a camera source: renders every camera of the scene it follows.

It follows one of two things:
- a twin in the same process (`follow_twin`: the app's simulated arm, or the mirror of a
  remote arm, for a preview without camera nodes): each capture copies the twin's state
  under its lock into a view of its own and renders off the lock, so rendering never holds
  up physics;
- the sim arm node's SimWorld messages on the bus (`follow_bus`, the camera node): it
  builds the same seeded scene, copies each newest qpos in and renders. Nothing is
  returned before the first SimWorld arrives.
"""

from __future__ import annotations

import time

import mujoco
import zenoh

from robograsp.bus.protocol import Keys, SimWorld
from robograsp.bus.receiver import Inbox
from robograsp.hardware.arm import TwinHolder
from robograsp.hardware.camera import CameraImage, CameraSource
from robograsp.hardware.sim_arm import SimArmConfig, build_twin
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin


class SimCameraSource(CameraSource):
    """Use `follow_twin` or `follow_bus`."""

    def __init__(self, view: Twin | None, holder: TwinHolder | None = None,
                 inbox: Inbox[SimWorld] | None = None) -> None:
        self._holder = holder
        self._inbox = inbox
        self._source: Twin | None = holder.twin if holder is not None else None
        self._view = view
        self.camera_names = (view or holder.twin).cameras  # type: ignore[union-attr]
        self.mismatched = 0  # SimWorld messages of another scene (task/target/size)
        self._applied_stamp = self._world_stamp = -1.0
        self.render_ms = 0.0

    @classmethod
    def follow_twin(cls, holder: TwinHolder) -> SimCameraSource:
        return cls(None, holder=holder)

    @classmethod
    def follow_bus(cls, session: zenoh.Session, keys: Keys, spec: RobotSpec,
                   cfg: SimArmConfig, scene: SceneConfig,
                   arm: str | None = None) -> SimCameraSource:
        return cls(build_twin(spec, cfg, scene),
                   inbox=Inbox(session, keys.sim_world(arm or spec.name), SimWorld.decode))

    @property
    def twin(self) -> Twin | None:
        """The twin rendered (None before the first capture of a followed twin)."""
        return self._view

    def start(self) -> None:
        pass

    def stop(self) -> None:
        if self._inbox is not None:
            self._inbox.close()
        if self._view is not None:
            self._view.close()
            self._view = None

    def capture(self) -> list[CameraImage]:
        t0 = time.monotonic()
        view = self._sync_twin() if self._holder is not None else self._sync_bus()
        if view is None:
            return []
        stamp = self._world_stamp if self._inbox is not None else time.time()
        images = [CameraImage(c, view.render(c), view.intrinsics(c), stamp,
                              view.extrinsics(c)) for c in view.cameras]
        self.render_ms = (time.monotonic() - t0) * 1000.0
        return images

    def _sync_twin(self) -> Twin:
        holder = self._holder
        assert holder is not None
        with holder.lock:  # held only to copy the state
            if self._view is None or self._source is not holder.twin:
                # A new scene (task or target): its renderer is made here, and the old
                # view's is released here, on the thread that owns the GL context.
                if self._view is not None:
                    self._view.close()
                self._source = holder.twin
                self._view = self._source.view()
                self.camera_names = self._view.cameras
            else:
                self._view.copy_state_from(self._source)
        return self._view

    def _sync_bus(self) -> Twin | None:
        assert self._inbox is not None and self._view is not None
        received = self._inbox.latest()
        if received is None:
            time.sleep(0.01)
            return None
        world = received.message
        twin = self._view
        if (world.task, world.target) != (twin.task.name, twin.target) or (
                world.qpos.shape != (twin.model.nq,)):
            if world.stamp != self._applied_stamp:
                self.mismatched += 1
                self._applied_stamp = world.stamp
            return None
        self._applied_stamp = self._world_stamp = world.stamp
        twin.data.qpos[:] = world.qpos
        mujoco.mj_forward(twin.model, twin.data)
        return twin
