"""An arm node on the bus as an arm driver: the app's side of the bus adapter.

`ArmNode` (arm_node.py) puts any driver on the bus; `RemoteArm` takes it off again, so the
app drives a remote arm through the same `ArmDriver` interface as one in its own process.

Commands go out only while the arm is *ready*: its liveliness token is alive and its
newest state is younger than `stale_after`. A killed node drops its token at once (its
session closes); a hung node or a cut cable shows as stale state. Either way no motion is
sent, and the control loop re-seeds from the arm's state when it returns.

The driver keeps a *mirror* twin of the task scene: the arm follows every ArmState, and
with the sim arm node the whole scene follows SimWorld. The mirror serves the dashboard's
3D view, the tool pose (forward kinematics of the measured joints) and episode metadata.
"""

from __future__ import annotations

import itertools
import threading
import time

import numpy as np
import zenoh

from robograsp.bus.protocol import ArmCommand, ArmState, Keys, SimWorld
from robograsp.bus.receiver import Inbox, Presence
from robograsp.errors import ConfigError
from robograsp.geometry import FloatArray
from robograsp.hardware.arm import ArmDriver, DriverReading, TwinHolder
from robograsp.hardware.mirror import ArmMirror
from robograsp.hardware.sim_arm import SimArmConfig, build_twin
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin

STALE_AFTER = 0.5  # [s] without ArmState: the arm counts as lost
NO_STATE = "no_state"


class RemoteArm(ArmDriver):
    def __init__(self, spec: RobotSpec, session: zenoh.Session, keys: Keys,
                 mirror: SimArmConfig, scene: SceneConfig | None = None,
                 arm: str | None = None, stale_after: float = STALE_AFTER) -> None:
        self.spec = spec
        self.session = session
        self.keys = keys
        self.arm = arm or spec.name
        self.stale_after = stale_after
        self.n_joints = len(spec.arm_joints)
        self._mirror = ArmMirror(spec, build_twin(spec, mirror, scene))
        self._seq = itertools.count()
        self.sent = 0
        self.dropped = 0  # commands not sent because the arm was not ready
        self.world_mismatch = 0
        self._state: Inbox[ArmState] | None = None
        self._world: Inbox[SimWorld] | None = None
        self._presence: Presence | None = None
        self._publisher: zenoh.Publisher | None = None

    # --- the mirror ---------------------------------------------------------------------
    @property
    def lock(self) -> threading.RLock:
        return self._mirror.lock

    @property
    def twin(self) -> Twin:
        return self._mirror.twin

    def scene(self) -> TwinHolder:
        return self

    # --- ArmDriver ----------------------------------------------------------------------
    def start(self) -> None:
        if self._publisher is not None:
            return
        self._publisher = self.session.declare_publisher(
            self.keys.arm_command(self.arm), congestion_control=zenoh.CongestionControl.DROP)
        self._state = Inbox(self.session, self.keys.arm_state(self.arm),
                            lambda raw: ArmState.decode(raw, self.n_joints), self._mirror_state)
        self._world = Inbox(self.session, self.keys.sim_world(self.arm), SimWorld.decode,
                            self._mirror_world)
        self._presence = Presence(self.session, self.keys.arm_alive(self.arm))

    def stop(self) -> None:
        for part in (self._state, self._world, self._presence):
            if part is not None:
                part.close()
        if self._publisher is not None:
            self._publisher.undeclare()
        self._state = self._world = self._presence = self._publisher = None

    @property
    def alive(self) -> bool:
        return self._presence is not None and self._presence.alive(
            self.keys.arm_alive(self.arm))

    @property
    def ready(self) -> bool:
        """The node is there and has sent its state since it (re)appeared: a node that
        restarts within `stale_after` must not count as ready on its earlier life's last
        state, or the loop would re-seed from where the arm was, not where it is, and
        command the arm back there."""
        presence, state = self._presence, self._state
        if self._publisher is None or presence is None or state is None:
            return False
        since = presence.since(self.keys.arm_alive(self.arm))
        received = state.latest()
        return (since is not None and received is not None and received.arrived >= since
                and time.monotonic() - received.arrived < self.stale_after)

    def read(self) -> DriverReading:
        received = self._state.latest() if self._state is not None else None
        if received is None:  # nothing yet: the mirror's home pose, flagged
            with self.lock:
                q = self.twin.arm_qpos()
            return DriverReading(q, 0.0, (NO_STATE,), stamp=-float("inf"))
        state = received.message
        return DriverReading(state.q.copy(), state.gripper, state.faults,
                             stamp=received.arrived)

    def command(self, q: FloatArray, gripper: float) -> None:
        if not self.ready or self._publisher is None:
            self.dropped += 1  # never send motion to an arm that is gone or stale
            return
        cmd = ArmCommand(np.asarray(q, np.float64), float(np.clip(gripper, 0.0, 1.0)),
                         next(self._seq), time.time())
        self._publisher.put(cmd.encode())
        self.sent += 1

    def reset_scene(self, task: str | None, target: str | None) -> bool:
        """The scene is the arm node's: only the current one is accepted (nothing to do)."""
        twin = self.twin
        if (task or twin.task.name) != twin.task.name or (target or twin.target) != twin.target:
            raise ConfigError(f"the arm node runs {twin.task.name}/{twin.target}; "
                              f"restart it (and teleop-app --task) to change the task")
        return False

    # --- mirror (on zenoh's threads: short) ------------------------------------------------
    def _mirror_state(self, state: ArmState) -> None:
        self._mirror.follow(state.q, state.gripper)

    def _mirror_world(self, world: SimWorld) -> None:
        if world.task != self.twin.task.name or not self._mirror.follow_scene(world.qpos):
            self.world_mismatch += 1

    # --- status -------------------------------------------------------------------------
    def link_status(self) -> dict[str, dict[str, object]]:
        state = self._state
        received = state.latest() if state is not None else None
        age = state.age() if state is not None else float("inf")
        return {f"arm/{self.arm}": {
            "alive": self.alive, "ready": self.ready,
            "hz": round(state.rate(), 1) if state is not None else 0.0,
            "age_ms": round(age * 1000.0, 1) if np.isfinite(age) else None,
            "faults": list(received.message.faults) if received else [NO_STATE],
            "rejected": state.rejected if state is not None else 0,
            "last_error": state.last_error if state is not None else "",
            "commands_sent": self.sent, "commands_dropped": self.dropped,
        }}
