"""Camera rigs: what the dashboard shows and the recorder stores.

A rig delivers *snapshots* at a fixed rate: one image per camera plus the robot state
read at the same instant, in the episode schema's layout (robograsp.sim.observe.
Observation). Listeners (the recorder, the dashboard) are called on the rig's thread with
each new snapshot and must return quickly.
"""

from __future__ import annotations

import abc
import threading
from collections.abc import Callable
from typing import Any, ClassVar, Protocol

from robograsp.geometry import FloatArray
from robograsp.sim.observe import Observation
from robograsp.sim.twin import Twin

SnapshotListener = Callable[[Observation], None]


class TwinHolder(Protocol):
    """A robot with a twin (the simulated arm itself, or the mirror of a remote arm) and
    the lock that guards it."""

    lock: threading.RLock
    twin: Twin


class CameraRig(abc.ABC):
    kind: ClassVar[str]
    needs_bus: ClassVar[bool] = False  # the app opens its zenoh session for this kind
    registry: ClassVar[dict[str, type["CameraRig"]]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if getattr(cls, "kind", None):
            CameraRig.registry[cls.kind] = cls

    @classmethod
    def create(cls, robot: Any, ctx: Any) -> "CameraRig":
        """Build for `robot` (whose twin it renders or mirrors) from a
        `teleop_app.devices.DeviceContext` (the factory's one signature); every
        registered kind overrides it."""
        raise NotImplementedError(f"{cls.__name__} cannot be built by the device factory")

    def __init__(self, fps: float) -> None:
        self.fps = fps
        self._listeners: list[SnapshotListener] = []

    def add_listener(self, listener: SnapshotListener) -> None:
        self._listeners.append(listener)

    def _publish(self, snapshot: Observation) -> None:
        for listener in self._listeners:
            listener(snapshot)

    @property
    @abc.abstractmethod
    def camera_names(self) -> tuple[str, ...]: ...

    @abc.abstractmethod
    def intrinsics(self, camera: str) -> FloatArray: ...

    @abc.abstractmethod
    def image_size(self, camera: str) -> tuple[int, int]:
        """(width, height) [px] of `camera`'s images."""

    def link_status(self) -> dict[str, dict[str, Any]]:
        """Per remote camera: liveliness, rate and counters (empty for in-process rigs)."""
        return {}

    # Frames from the bus refused since start (count, and the newest reason); in-process
    # rigs render their own frames and never refuse one.
    last_bad_frame: str = ""

    @property
    def bad_frames(self) -> int:
        return 0

    @abc.abstractmethod
    def start(self) -> None: ...

    @abc.abstractmethod
    def stop(self) -> None: ...

    @abc.abstractmethod
    def latest(self) -> Observation | None:
        """The newest snapshot, or None before the first one."""
