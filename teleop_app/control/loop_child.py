"""The control loop's own process: the same ControlLoop, fed through shared memory.

Why a process: the app's threads (viser serving dashboard tabs, the recorder, the HTTP
servers) share one GIL, and five dashboard tabs cost a 200 Hz loop in the app 2-5 ticks a
second (docs/reliability.md). Here the loop has an interpreter of its own; it reads the
newest headset frame, arm state and policy plan from `shared.Slot`s, writes its joint
target into one, and wakes the app's link thread, which hands the target to the robot. The
app wakes it in turn through a pipe when a headset pose arrives, so the pose is answered
at once rather than at the next slot (control/loop.py).

It never waits on the app: a stalled or dead app shows as an arm state that stops being
refreshed, and after `STATE_STALE_AFTER` the loop treats the arm as offline (it holds and
re-seeds when the state returns). It exits when the app closes its command pipe.
"""

from __future__ import annotations

import gc
import os
import select
import signal
import sys
import time
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from robograsp.control.ik import IKController
from robograsp.geometry import FloatArray, Pose
from robograsp.sim.robot_spec import load_robot_spec
from teleop_app.control import shared
from teleop_app.control.loop import ControlLoop, LoopConfig, LoopStatus, Plan
from teleop_app.devices.robot import DeviceNotConnectedError, RobotState, checked_target
from teleop_app.teleop.clutch import Calibration
from teleop_app.teleop.safety import SafetyConfig
from teleop_app.teleop.xr_input import ReceivedFrame
from teleop_app.teleop.xr_messages import SQUEEZE, TRIGGER, XRController, XRFrame, XRPose

STATE_STALE_AFTER = 0.5  # [s] without a fresh arm state from the app: the arm is offline
# Scheduled ticks between refreshes of the percentiles in the status slot (5 Hz at 200 Hz:
# the dashboard shows them at about that rate). They cost 0.3-0.6 ms, on the loop's thread
# after its command, and a pose arriving meanwhile waits for them.
STATS_EVERY = 40
SOURCES = ("none", "xr", "gizmo", "policy")
SAFETY_STATES = ("ok", "hold", "stale", "rejected", "jump rejected", "speed limited",
                 "at workspace limit", "error", "arm offline")


@dataclass(frozen=True)
class ChildConfig:
    """Everything the child builds its loop from (picklable: it crosses to the process)."""

    robot: str  # robot spec, built-in name or YAML path
    hand: str
    safety: SafetyConfig
    loop: LoopConfig
    slot_sizes: dict[str, int]  # the shared.SlotTable layout: slot name -> float64 count


class SlotRobot:
    """The arm as the loop's process sees it (an `ArmPort`, teleop_app/devices/robot.py):
    state from a slot, targets into one; the app hands each target to its Robot."""

    def __init__(self, spec: Any, state: shared.Slot, command: shared.Slot, wake_fd: int) -> None:
        self.spec = spec
        n = len(spec.arm_joints)
        self._state, self._command, self._wake_fd = state, command, wake_fd
        self._state_layout = shared.arm_state_layout(n)
        self._command_layout = shared.arm_command_layout(n)
        self.epoch = 0  # the app's resync count; a target computed before it is dropped
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    @property
    def ready(self) -> bool:
        row = self._state.read()
        if row is None or not self._connected:
            return False
        layout = self._state_layout
        fresh = time.monotonic() - layout.scalar(row, "written") < STATE_STALE_AFTER
        return bool(layout.scalar(row, "ready")) and fresh

    def read_state(self) -> RobotState:
        row = self._state.read()
        if row is None:
            raise DeviceNotConnectedError("the app has not written the arm's state yet")
        layout = self._state_layout
        ee = layout.get(row, "ee")
        return RobotState(q=layout.get(row, "q").copy(), gripper=layout.scalar(row, "gripper"),
                          ee_pose=Pose.make(ee[:3], ee[3:]), stamp=layout.scalar(row, "stamp"))

    def command(self, q: FloatArray, gripper: float, answers: float | None = None) -> None:
        target = checked_target(self.spec, q, gripper)
        self._command.write(self._command_layout.pack(
            epoch=self.epoch, written=time.monotonic(), answers=answers or 0.0,
            gripper=float(gripper), q=target))
        try:
            os.write(self._wake_fd, b"\x01")
        except BlockingIOError:
            pass  # the app is far behind and its pipe is full: it reads the newest anyway


class SlotXRInput:
    """The driving hand's newest frame, as `XRInput.latest()` would give it."""

    def __init__(self, hand: str, slot: shared.Slot) -> None:
        self.hand = hand
        self._slot = slot
        n_buttons = max(SQUEEZE, TRIGGER) + 1
        self._buttons = [0.0] * n_buttons

    def latest(self) -> ReceivedFrame | None:
        row = self._slot.read()
        if row is None or not shared.XR.scalar(row, "present"):
            return None
        xr = shared.XR
        buttons = list(self._buttons)
        buttons[SQUEEZE], buttons[TRIGGER] = xr.scalar(row, "squeeze"), xr.scalar(row, "trigger")
        controller = XRController(XRPose(xr.get(row, "pos").copy(), xr.get(row, "quat").copy()),
                                  tuple(buttons), ())
        return ReceivedFrame(XRFrame(0, 0.0, None, {self.hand: controller}),
                             xr.scalar(row, "received"), str(int(xr.scalar(row, "source"))),
                             xr.scalar(row, "sent"))


class ChildLoop(ControlLoop):
    """ControlLoop that takes its plan from a slot and reports through one, every tick."""

    def __init__(self, robot: SlotRobot, ik: IKController, xr: Any, safety: SafetyConfig,
                 config: LoopConfig, plan: shared.Slot, status: shared.Slot,
                 pose_fd: int | None = None) -> None:
        super().__init__(robot, ik, xr, safety, config)
        self.slot_robot = robot
        self._pose_fd = pose_fd  # readable when the app has written a new headset pose
        self._plan_slot, self._status_slot = plan, status
        self._plan_version = -1.0
        self._stats: LoopStatus | None = None
        self._reports = 0  # ticks reported (`ticks` stands still while the arm is offline)

    def tick(self, dt: float, now: float | None = None, scheduled: bool = True) -> None:
        self._read_plan()
        super().tick(dt, now, scheduled)
        self._write_status(scheduled)

    def _command(self, q: FloatArray, gripper: float, answers: float | None) -> None:
        self.slot_robot.command(q, gripper, answers)

    def _wait_for_pose(self, timeout: float) -> bool:
        fd = self._pose_fd
        if fd is None:
            time.sleep(timeout)
            return False
        readable, _, _ = select.select([fd], [], [], timeout)
        if not readable:
            return False
        try:
            if not os.read(fd, 4096):  # the app closed its end: wait on the clock alone
                self._pose_fd = None
                return False
        except BlockingIOError:
            return False
        return self._running.is_set()

    def resync_to(self, epoch: int) -> None:
        """The app reset the scene (and wrote the new state first): re-seed from it, and
        stamp later targets with `epoch` so the app drops any computed before."""
        with self._lock:
            self.slot_robot.epoch = epoch
            self._resync_locked()
            self.gripper = 0.0

    def _read_plan(self) -> None:
        slot = self._plan_slot
        if slot.version == self._plan_version:
            return
        self._plan_version = slot.version
        row = slot.read()
        p = shared.PLAN
        if row is None or not p.scalar(row, "present"):
            self.set_plan(None)
            return
        self.set_plan(Plan(p.get(row, "pos").copy() if p.scalar(row, "has_pos") else None,
                           p.scalar(row, "gripper"), p.scalar(row, "stamp"),
                           p.scalar(row, "period"), int(p.scalar(row, "generation")),
                           p.scalar(row, "yaw")))

    def _write_status(self, scheduled: bool = True) -> None:
        if self._stats is None or (scheduled and self._reports % STATS_EVERY == 0):
            self._stats = self.status()
        if scheduled:
            self._reports += 1
        stats = self._stats
        with self._lock:
            commanded, gripper, engaged = self.safety.commanded, self.gripper, self.clutch.engaged
            source, safety_state = self.source, self.safety.stats.state
            rejected, ik_error = self.safety.stats.rejected_jumps, self.ik_error
        self._status_slot.write(shared.STATUS.pack(
            commanded=commanded.as_array(), gripper=gripper, engaged=float(engaged),
            source=_index(SOURCES, source), safety_state=_index(SAFETY_STATES, safety_state),
            rejected_jumps=rejected, ik_error_mm=ik_error * 1000.0, loop_hz=stats.loop_hz,
            latency_ms_p50=stats.latency_ms_p50, latency_ms_p99=stats.latency_ms_p99,
            jitter_ms_p99=stats.jitter_ms_p99, tick_ms_p99=stats.tick_ms_p99,
            skipped_slots=stats.skipped_slots, ticks=self.ticks, taken_over=self._taken_over,
            pose_ticks=self.pose_ticks, written=time.monotonic()))


def _index(names: tuple[str, ...], name: str) -> int:
    return names.index(name) if name in names else -1


def main(conn: Connection, wake_fd: int, memory_fd: int, pose_fd: int | None = None) -> None:
    """The process's entry point: the first message on `conn` is the ChildConfig."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the app's; it stops us in order
    try:
        config: ChildConfig = conn.recv()
        table = shared.SlotTable(memory_fd, config.slot_sizes)
        loop = _build(config, table, wake_fd, pose_fd)
    except (EOFError, OSError):
        return  # the app went away before we started
    except Exception:  # noqa: BLE001 - reported to the app, which raises it at start
        conn.send(("failed", traceback.format_exc()))
        return
    loop.start()
    while loop.scheduling == "not started":
        time.sleep(0.001)
    gc.collect()
    gc.freeze()  # the imports and the IK model: never rescanned (see app.py)
    conn.send(("started", loop.scheduling, os.getpid()))
    try:
        _serve(loop, conn)
    finally:
        loop.stop()


def _build(config: ChildConfig, table: shared.SlotTable, wake_fd: int,
           pose_fd: int | None = None) -> ChildLoop:
    spec = load_robot_spec(config.robot)
    os.set_blocking(wake_fd, False)
    if pose_fd is not None:
        os.set_blocking(pose_fd, False)
    robot = SlotRobot(spec, table["state"], table["command"], wake_fd)
    robot.connect()
    xr = SlotXRInput(config.hand, table["xr"])
    return ChildLoop(robot, IKController(spec), xr, config.safety, config.loop,
                     table["plan"], table["status"], pose_fd)


def _serve(loop: ChildLoop, conn: Connection) -> None:
    """The app's requests, until it says stop or goes away (EOF)."""
    handlers: dict[str, Any] = {
        "gizmo": lambda pos: loop.set_gizmo_target(np.asarray(pos)),
        "jog": lambda delta: loop.jog(np.asarray(delta)),
        "nudge_gripper": loop.nudge_gripper,
        "turn": loop.turn,
        "wrist_yaw": loop.set_wrist_yaw,
        "gripper": loop.set_gripper,
        "calibration": lambda rotation: loop.set_calibration(Calibration(np.asarray(rotation))),
    }
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        name, args = message[0], message[1:]
        if name == "stop":
            return
        try:
            if name == "resync":
                loop.resync_to(int(args[0]))
                conn.send(("resynced", int(args[0])))
            elif name in handlers:
                handlers[name](*args)
        except Exception:  # noqa: BLE001 - one bad request must not end the loop
            print(f"control loop: request {name!r} failed:\n{traceback.format_exc()}",
                  file=sys.stderr, flush=True)


if __name__ == "__main__":
    main(Connection(int(sys.argv[1])), int(sys.argv[2]), int(sys.argv[3]),
         int(sys.argv[4]) if len(sys.argv) > 4 else None)
