"""An arm node on the zenoh bus as the app's robot (robograsp/bus/protocol.py).

Commands go out only while the arm is *ready*: its liveliness token is alive and its
newest state is younger than `stale_after`. A killed node drops its token at once (its
session closes); a hung node or a cut cable shows as stale state. Either way the app
stops sending motion, and the control loop re-seeds from the arm's state when it returns.

The robot keeps a *mirror* twin of the task scene: the arm follows every ArmState, and with
the sim arm node the whole scene follows SimWorld. The mirror serves the dashboard's 3D
view, the tool pose (forward kinematics of the measured joints) and the episode metadata.
"""

from __future__ import annotations

import itertools
import threading
import time
from typing import Any

import mujoco
import numpy as np
import zenoh

from robograsp.bus.protocol import ArmCommand, ArmState, Keys, SimWorld
from robograsp.bus.receiver import Inbox, Presence
from robograsp.errors import ConfigError
from robograsp.geometry import FloatArray
from robograsp.nodes.sim_arm import SimArmConfig, build_twin
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.sim.twin import Twin
from teleop_app.robots.base import Robot, RobotState, requires_connection

STALE_AFTER = 0.5  # [s] without ArmState: the arm counts as lost
NO_STATE = "no_state"


class ZenohRobot(Robot):
    kind = "zenoh"
    needs_bus = True

    @classmethod
    def create(cls, ctx: Any) -> ZenohRobot:
        bus, keys = ctx.require_bus("--robot zenoh")
        return cls(ctx.spec, ctx.task, ctx.target, ctx.seed, ctx.scene, bus, keys, ctx.arm)

    def __init__(self, spec: RobotSpec, task: str, target: str | None, seed: int,
                 scene: SceneConfig, session: zenoh.Session, keys: Keys,
                 arm: str | None = None, stale_after: float = STALE_AFTER) -> None:
        super().__init__(spec)
        self.session = session
        self.keys = keys
        self.arm = arm or spec.name
        self.stale_after = stale_after
        self.lock = threading.RLock()  # guards the mirror (shared with the camera rigs)
        self.twin: Twin = build_twin(spec, SimArmConfig(task, target, seed), scene)
        m = self.twin.model
        self._arm_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in spec.arm_joints])
        self._grip_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in spec.gripper.joints])
        self.realtime_factor = 0.0  # physics runs in the node; kept for the status body
        self._seq = itertools.count()
        self._connected = False
        self.sent = 0
        self.dropped = 0  # commands not sent because the arm was not ready
        self.world_mismatch = 0
        self._state: Inbox[ArmState] | None = None
        self._world: Inbox[SimWorld] | None = None
        self._presence: Presence | None = None
        self._publisher: zenoh.Publisher | None = None

    # --- Robot --------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        if self._connected:
            return
        n = len(self.spec.arm_joints)
        self._publisher = self.session.declare_publisher(
            self.keys.arm_command(self.arm), congestion_control=zenoh.CongestionControl.DROP)
        self._state = Inbox(self.session, self.keys.arm_state(self.arm),
                            lambda raw: ArmState.decode(raw, n), self._mirror_state)
        self._world = Inbox(self.session, self.keys.sim_world(self.arm), SimWorld.decode,
                            self._mirror_world)
        self._presence = Presence(self.session, self.keys.arm_alive(self.arm))
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False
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
        return (self._connected and self.alive and self._state is not None
                and self._state.age() < self.stale_after)

    @requires_connection
    def read_state(self) -> RobotState:
        received = self._state.latest() if self._state is not None else None
        with self.lock:
            ee = self.twin.ee_pose()
            if received is None:  # nothing yet: the mirror's home pose, flagged
                return RobotState(q=self.twin.arm_qpos(), gripper=0.0, ee_pose=ee,
                                  stamp=-float("inf"), faults=(NO_STATE,))
        state = received.message
        return RobotState(q=state.q.copy(), gripper=state.gripper, ee_pose=ee,
                          stamp=received.arrived, faults=state.faults)

    @requires_connection
    def command(self, q: FloatArray, gripper: float) -> None:
        q = self._checked_target(q)
        if not self.ready or self._publisher is None:
            self.dropped += 1  # never send motion to an arm that is gone or stale
            return
        cmd = ArmCommand(q, float(np.clip(gripper, 0.0, 1.0)), next(self._seq), time.time())
        self._publisher.put(cmd.encode())
        self.sent += 1

    def reset_scene(self, task: str | None = None, target: str | None = None) -> None:
        """The scene is the arm node's: only the current one is accepted (no-op)."""
        if (task or self.twin.task.name) != self.twin.task.name or (
                target or self.twin.target) != self.twin.target:
            raise ConfigError(f"the arm node runs {self.twin.task.name}/{self.twin.target}; "
                              f"restart it (and teleop-app --task) to change the task")

    # --- mirror (on zenoh's threads: short) ------------------------------------------------
    def _mirror_state(self, state: ArmState) -> None:
        g = self.spec.gripper
        with self.lock:
            self.twin.data.qpos[self._arm_qadr] = state.q
            self.twin.data.qpos[self._grip_qadr] = (
                g.joint_open + state.gripper * (g.joint_closed - g.joint_open))
            mujoco.mj_kinematics(self.twin.model, self.twin.data)

    def _mirror_world(self, world: SimWorld) -> None:
        with self.lock:
            if world.qpos.shape != (self.twin.model.nq,) or world.task != self.twin.task.name:
                self.world_mismatch += 1
                return
            self.twin.data.qpos[:] = world.qpos
            mujoco.mj_forward(self.twin.model, self.twin.data)

    # --- status -------------------------------------------------------------------------
    def link_status(self) -> dict[str, dict[str, Any]]:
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
