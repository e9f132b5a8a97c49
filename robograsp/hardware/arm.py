"""The arm: the one base class every arm implements, wherever it runs.

An `ArmDriver` is joint-position control plus a parallel gripper. The same driver object
runs in the app's process (teleop_app/devices/robot.py wraps it for the control loop) or
behind an arm node on the bus (robograsp/nodes/arm_node.py); the app reaches a node's arm
through `RemoteArm` (robograsp/nodes/remote_arm.py), itself a driver. IK runs in the app,
against the robot spec, the same for every arm: a driver only ever sees joint targets.

A driver for a new arm implements the five abstract methods; the hooks below have defaults
that suit a physical arm (docs/robots.md has a worked example).
"""

from __future__ import annotations

import abc
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from robograsp.geometry import FloatArray

if TYPE_CHECKING:
    import zenoh

    from robograsp.bus.protocol import Keys
    from robograsp.sim.twin import Twin


@dataclass(frozen=True)
class DriverReading:
    """q: (N,) measured joint positions [rad]; gripper: measured closure 0..1; faults: the
    driver's active fault names (vendor error codes, e-stop ...); stamp: time.monotonic()
    of the measurement when the driver knows it (a bus arm: when the state arrived; -inf:
    never), None for "now"."""

    q: FloatArray
    gripper: float
    faults: tuple[str, ...] = ()
    stamp: float | None = None


class TwinHolder(Protocol):
    """A twin showing an arm's scene and the lock that guards it: the simulated arm's own
    physics, or a mirror that follows a remote arm. Readers copy under the lock."""

    @property
    def lock(self) -> threading.RLock: ...

    @property
    def twin(self) -> Twin: ...


class ArmDriver(abc.ABC):
    """One arm. `start` before use, `stop` after; `read` and `command` are called from the
    control loop's thread and must return quickly."""

    n_joints: int

    @abc.abstractmethod
    def start(self) -> None:
        """Connect to the arm (vendor SDK, servo loop ...)."""

    @abc.abstractmethod
    def stop(self) -> None: ...

    @abc.abstractmethod
    def read(self) -> DriverReading:
        """The newest measurement; must not block for long (called at the state rate)."""

    @abc.abstractmethod
    def command(self, q: FloatArray, gripper: float) -> None:
        """Joint-position targets (N,) [rad] and a gripper command 0 open..1 closed."""

    def hold(self) -> None:
        """Stop where the arm is: target the measured position, keep the gripper as it is."""
        reading = self.read()
        self.command(reading.q, reading.gripper)

    # --- hooks with defaults (a physical arm in this process needs none of them) --------
    @property
    def ready(self) -> bool:
        """Whether a command now reaches the arm (a remote arm: its node is there and its
        state fresh). The control loop commands only a ready arm."""
        return True

    def scene(self) -> TwinHolder | None:
        """A twin showing this arm's scene, if the driver keeps one (the simulated arm's
        physics; a remote arm's mirror). Without one the app keeps its own mirror."""
        return None

    def reset_scene(self, task: str | None, target: str | None) -> bool:
        """Start a new episode's scene; True if this driver owns the scene and reset it
        (the twin), False if the scene is the world's (a physical arm: people reset it)."""
        return False

    @property
    def realtime_factor(self) -> float:
        """Simulated / wall time of a simulated arm; 0 for anything else."""
        return 0.0

    def link_status(self) -> dict[str, dict[str, object]]:
        """Per remote node: liveliness, rate and counters (empty for an arm in-process)."""
        return {}

    def bus_extras(self, session: zenoh.Session, keys: Keys,
                   arm: str) -> Callable[[], None] | None:
        """Something the arm node calls after each state it publishes, or None (most arms).
        The twin publishes its whole scene there, for the sim camera node."""
        return None
