"""The app's side of the control-loop process (teleop_app/control/loop_child.py).

    XRInput.push ──► xr slot + pose pipe ─┐
    link thread: robot state ► slot ├──► loop process: clutch ► safety ► IK ──► command slot
    PolicyRunner.set_plan ► slot ───┘        (its own GIL, SCHED_FIFO)          │ + wake pipe
    dashboard / keys ► command pipe ─┘                                           ▼
                         link thread (SCHED_FIFO): robot.command(q, gripper) ◄──┘

`LoopProcess` has the methods and properties of `ControlLoop` that the app, dashboard and
policy runner use, so the app holds either. The link thread is the only thread here on the
loop's path; it runs under the loop's priority and takes no app lock except the robot's
own (the twin's command never waits; a remote arm's publishes).

Safe when a side fails: if the loop process dies, no target is sent (the twin holds its
last one, an arm node's watchdog holds) and the status says so; if the app stalls, the
loop sees the arm state go stale and holds.
"""

from __future__ import annotations

import os
import select
import socket
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from robograsp.errors import ConfigError, RoboGraspError
from robograsp.geometry import FloatArray, Pose
from teleop_app.control import shared
from teleop_app.control.loop import LoopConfig, LoopStatus, Plan, set_realtime
from teleop_app.control.loop_child import SAFETY_STATES, SOURCES, ChildConfig
from teleop_app.devices.robot import ArmPort
from teleop_app.teleop.clutch import Calibration
from teleop_app.teleop.safety import SafetyConfig
from teleop_app.teleop.xr_input import ReceivedFrame, XRInput
from teleop_app.teleop.xr_messages import SQUEEZE, TRIGGER

START_TIMEOUT = 60.0  # [s] for the process to import, build its IK and report
REPLY_TIMEOUT = 2.0  # [s] for a resync to be acknowledged
STATE_EVERY = 0.005  # [s] between arm-state refreshes written for the loop
LINK_WAIT = 0.01  # [s] the link thread waits for a target before refreshing the state


class LoopProcessError(RoboGraspError):
    """The control-loop process did not start, or did not answer."""


class LoopProcess:
    """The control loop in a child process, driven like ControlLoop."""

    def __init__(self, robot: ArmPort, robot_name: str, xr: XRInput, safety: SafetyConfig,
                 config: LoopConfig | None = None) -> None:
        self.robot = robot
        self.xr = xr
        self.config = config or LoopConfig()
        self.wrist_yaw = self.config.wrist_yaw  # follows the task (set_wrist_yaw)
        n = len(robot.spec.arm_joints)
        self._state_layout = shared.arm_state_layout(n)
        self._command_layout = shared.arm_command_layout(n)
        self._table = shared.SlotTable.create({
            "xr": shared.XR.size, "state": self._state_layout.size,
            "command": self._command_layout.size, "plan": shared.PLAN.size,
            "status": shared.STATUS.size})
        self._slots = self._table.slots
        self._child_config = ChildConfig(robot_name, xr.hand, safety, self.config,
                                         self._table.sizes)
        self._process: subprocess.Popen[bytes] | None = None
        self._conn: Connection | None = None
        self._wake_fd: int | None = None
        self._send_lock = threading.Lock()
        self._epoch = 0
        self._sources: dict[str, int] = {}
        self._link: threading.Thread | None = None
        self._running = threading.Event()
        # `commanded` until the loop reports (it starts from the tool, wrist top-down)
        self._initial = Pose.make(robot.read_state().ee_pose.pos, robot.spec.tool_down)
        self.scheduling = "not started"
        self.pid: int | None = None
        self.failure: str | None = None  # why the process is gone, once it is
        self._link_ms: list[float] = []
        self._pose_ms: list[float] = []  # pose arrival -> robot.command returned [ms]
        self._poses_answered = 0
        self._pose_wake: int | None = None  # written after each pose: the child answers it
        self._pose_lock = threading.Lock()

    # --- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        self._write_state()
        ours, theirs = socket.socketpair()
        wake_read, wake_write = os.pipe()
        pose_read, pose_write = os.pipe()
        os.set_blocking(pose_write, False)  # never block the XR server on a busy child
        self._pose_wake = pose_write  # closed by stop(), whatever happens below
        fds = (theirs.fileno(), wake_write, self._table.fd, pose_read)
        try:
            # A fresh interpreter (not fork: the app has threads; not multiprocessing's
            # spawn: it would re-import the caller's __main__). Only the child keeps its
            # ends open, so its exit is EOF here.
            self._process = subprocess.Popen(
                [sys.executable, "-m", "teleop_app.control.loop_child", *map(str, fds)],
                pass_fds=fds, stdin=subprocess.DEVNULL)
        finally:
            theirs.close()
            os.close(wake_write)
            os.close(pose_read)
        self._conn, self._wake_fd = Connection(ours.detach()), wake_read
        self._table.close_fd()
        # The link runs from now on: the arm state stays fresh while the child starts, so
        # its loop comes up with the arm ready (a stale one would make it drop the first
        # gizmo target as it re-seeds).
        self._running.set()
        self._link = threading.Thread(target=self._run_link, name="loop-link", daemon=True)
        self._link.start()
        try:
            self._conn.send(self._child_config)
            reply = self._reply(START_TIMEOUT, "start")
        except (LoopProcessError, OSError):
            self.stop()  # never leave a half-started loop behind
            raise
        if reply[0] != "started":
            self.stop()
            raise LoopProcessError(f"the control-loop process failed to start:\n{reply[1]}")
        self.scheduling, self.pid = str(reply[1]), int(reply[2])
        self.xr.on_frame = self._write_xr

    def stop(self) -> None:
        self.xr.on_frame = None
        self._running.clear()
        if self._link is not None:
            self._link.join(timeout=2.0)
            self._link = None
        if self._process is not None:
            try:
                self._send("stop")
            except LoopProcessError:
                pass  # already gone
            try:
                self._process.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait(timeout=2.0)
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._wake_fd is not None:
            os.close(self._wake_fd)
            self._wake_fd = None
        with self._pose_lock:  # never a write to a closed (or reused) descriptor
            if self._pose_wake is not None:
                os.close(self._pose_wake)
                self._pose_wake = None

    @property
    def alive(self) -> bool:
        return self._process is not None and self._process.poll() is None

    # --- inputs (ControlLoop's methods) -------------------------------------------------
    def set_gizmo_target(self, position: FloatArray) -> None:
        self._send("gizmo", _finite(position, 3, "gizmo target"))

    def jog(self, delta: FloatArray) -> None:
        self._send("jog", _finite(delta, 3, "jog"))

    def set_wrist_yaw(self, enabled: bool) -> None:
        self.wrist_yaw = bool(enabled)
        self._send("wrist_yaw", self.wrist_yaw)

    def turn(self, delta: float) -> None:
        self._send("turn", _finite([delta], 1, "wrist turn")[0])

    def nudge_gripper(self, delta: float) -> None:
        self._send("nudge_gripper", _finite([delta], 1, "gripper nudge")[0])

    def set_gripper(self, value: float) -> None:
        self._send("gripper", _finite([value], 1, "gripper")[0])

    def calibrate_from_head(self) -> bool:
        latest = self.xr.latest()
        if latest is None or latest.frame.head is None:
            return False
        rotation = Calibration.from_head(latest.frame.head.quat).rotation
        self._send("calibration", rotation.tolist())
        return True

    def resync(self) -> None:
        """Re-seed the loop from the arm (after a scene reset): the state is written first,
        and targets computed before the reset are dropped (they carry the old epoch)."""
        self._epoch += 1
        self._write_state()
        with self._send_lock:
            self._send_locked("resync", self._epoch)
            while True:
                reply = self._reply(REPLY_TIMEOUT, "resync")
                if reply == ("resynced", self._epoch):
                    return

    def set_plan(self, plan: Plan | None) -> None:
        p = shared.PLAN
        if plan is None:
            self._slots["plan"].write(p.pack(present=0.0))
            return
        self._slots["plan"].write(p.pack(
            present=1.0, has_pos=float(plan.pos is not None),
            pos=plan.pos if plan.pos is not None else 0.0, gripper=plan.gripper,
            stamp=plan.stamp, period=plan.period, generation=plan.generation, yaw=plan.yaw))

    def taken_over(self, generation: int) -> bool:
        row = self._slots["status"].read()
        return row is not None and int(shared.STATUS.scalar(row, "taken_over")) == generation

    # --- what the app reads -------------------------------------------------------------
    @property
    def commanded(self) -> Pose:
        row = self._slots["status"].read()
        if row is None:
            return self._initial
        c = shared.STATUS.get(row, "commanded")
        return Pose(c[:3].copy(), c[3:].copy())

    @property
    def gripper(self) -> float:
        row = self._slots["status"].read()
        return 0.0 if row is None else shared.STATUS.scalar(row, "gripper")

    @property
    def engaged(self) -> bool:
        row = self._slots["status"].read()
        return row is not None and bool(shared.STATUS.scalar(row, "engaged"))

    def status(self) -> LoopStatus:
        row = self._slots["status"].read()
        link = np.array(self._link_ms[-2000:]) if self._link_ms else np.zeros(1)
        pose = np.array(self._pose_ms[-500:]) if self._pose_ms else np.zeros(1)
        if row is None:
            row = shared.STATUS.pack(commanded=self._initial.as_array(), safety_state=1)
        s = shared.STATUS

        def value(name: str) -> float:
            return s.scalar(row, name)

        safety_state = _name(SAFETY_STATES, value("safety_state"))
        if self.failure is not None:
            safety_state = self.failure
        c = s.get(row, "commanded")
        return LoopStatus(
            target=Pose(c[:3].copy(), c[3:].copy()), gripper=value("gripper"),
            engaged=bool(value("engaged")), source=_name(SOURCES, value("source")),
            safety_state=safety_state, loop_hz=value("loop_hz") if self.failure is None else 0.0,
            ik_error_mm=value("ik_error_mm"), latency_ms_p50=value("latency_ms_p50"),
            latency_ms_p99=value("latency_ms_p99"), rejected_jumps=int(value("rejected_jumps")),
            jitter_ms_p99=value("jitter_ms_p99"), tick_ms_p99=value("tick_ms_p99"),
            skipped_slots=int(value("skipped_slots")),
            link_ms_p99=float(np.percentile(link, 99)),
            pose_to_command_ms_p50=float(np.percentile(pose, 50)),
            pose_to_command_ms_p99=float(np.percentile(pose, 99)),
            pose_ticks=int(value("pose_ticks")), poses_answered=self._poses_answered)

    # --- the pipes ----------------------------------------------------------------------
    def _send(self, *message: Any) -> None:
        with self._send_lock:
            self._send_locked(*message)

    def _send_locked(self, *message: Any) -> None:
        if self._conn is None or not self.alive:
            raise LoopProcessError(self.failure or "the control-loop process is not running")
        try:
            self._conn.send(message)
        except OSError as exc:
            raise LoopProcessError(f"the control-loop process is gone: {exc}") from exc

    def _reply(self, timeout: float, what: str) -> tuple[Any, ...]:
        deadline = time.monotonic() + timeout
        conn = self._conn
        while conn is not None and time.monotonic() < deadline:
            try:
                if conn.poll(0.05):
                    return tuple(conn.recv())
            except (EOFError, OSError):
                break
            if not self.alive:
                break
        code = self._process.poll() if self._process is not None else None
        raise LoopProcessError(f"the control-loop process did not answer {what} within "
                               f"{timeout:.0f} s (exit code {code})")

    # --- the slots the app writes -------------------------------------------------------
    def _write_xr(self, received: ReceivedFrame) -> None:
        controller = received.frame.controllers.get(self.xr.hand)
        source = self._sources.setdefault(received.source, len(self._sources))
        if controller is None:
            row = shared.XR.pack(present=0.0, received=received.received,
                                 sent=received.sent_at, source=source)
        else:
            row = shared.XR.pack(
                present=1.0, pos=controller.pose.pos, quat=controller.pose.quat,
                squeeze=controller.button(SQUEEZE), trigger=controller.button(TRIGGER),
                received=received.received, sent=received.sent_at, source=source)
        self._slots["xr"].write(row)
        if not self.config.pose_ticks:
            return
        with self._pose_lock:
            if self._pose_wake is not None:
                try:
                    os.write(self._pose_wake, b"\x01")
                except OSError:
                    pass  # full (the child is far behind: it reads the newest anyway) or gone

    def _write_state(self) -> None:
        robot = self.robot
        # `ready` before the state: a row saying "ready" then holds a state at least as new
        # as the one that made the arm ready. The other way round, an arm node coming back
        # between the two reads gave "ready" with its dead predecessor's last pose, and
        # the loop re-seeded from it and commanded the arm back there.
        ready = robot.ready
        state = robot.read_state()
        self._slots["state"].write(self._state_layout.pack(
            ready=float(ready), written=time.monotonic(), stamp=state.stamp,
            gripper=state.gripper, ee=state.ee_pose.as_array(), q=state.q))

    # --- the link thread ----------------------------------------------------------------
    def _run_link(self) -> None:
        set_realtime(self.config.realtime_priority)
        wake_fd = self._wake_fd
        assert wake_fd is not None
        command = self._slots["command"]
        layout = self._command_layout
        seen = command.version
        last_state = 0.0
        while self._running.is_set():
            readable, _, _ = select.select([wake_fd], [], [], LINK_WAIT)
            if readable:
                try:
                    if not os.read(wake_fd, 4096):
                        self._lost()
                        return
                except OSError:
                    self._lost()
                    return
            if command.version != seen:
                seen = command.version
                row = command.read()
                if row is not None:
                    self._apply(row, layout)
            now = time.monotonic()
            if now - last_state >= STATE_EVERY:
                last_state = now
                try:
                    self._write_state()
                except RoboGraspError:
                    pass  # the robot is disconnecting; the loop sees the state go stale
            if not readable and not self.alive:
                self._lost()
                return

    def _apply(self, row: FloatArray, layout: shared.Layout) -> None:
        if int(layout.scalar(row, "epoch")) != self._epoch:
            return  # computed before the last scene reset
        try:
            self.robot.command(layout.get(row, "q"), layout.scalar(row, "gripper"))
        except RoboGraspError:
            return  # refused by the robot (disconnecting)
        now = time.monotonic()
        self._link_ms.append((now - layout.scalar(row, "written")) * 1000.0)
        answers = layout.scalar(row, "answers")
        if answers > 0:
            self._poses_answered += 1
            self._pose_ms.append((now - answers) * 1000.0)
        if len(self._link_ms) > 4000:
            del self._link_ms[:2000]
        if len(self._pose_ms) > 2000:
            del self._pose_ms[:1000]

    def _lost(self) -> None:
        code = None
        if self._process is not None:
            try:  # its pipe closes a moment before it can be reaped
                code = self._process.wait(timeout=1.0)
            except subprocess.TimeoutExpired:
                pass
        self.failure = f"control process exited (code {code}): the arm holds"


def _finite(values: object, n: int, what: str) -> list[float]:
    """Checked here, so a bad input raises in the caller and never reaches the loop."""
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        array = np.full(n + 1, np.nan)  # not numbers: refused below, like a wrong length
    if array.shape != (n,) or not np.all(np.isfinite(array)):
        wanted = "a finite number" if n == 1 else f"{n} finite values"
        raise ConfigError(f"{what} must be {wanted}, got {values!r}")
    return [float(v) for v in array]


def _name(names: tuple[str, ...], index: float) -> str:
    i = int(index)
    return names[i] if 0 <= i < len(names) else "unknown"
