"""The control loop: newest teleop input -> clutch -> safety filter -> IK -> robot.

Runs on its own thread at a fixed rate (default 200 Hz): the robot gets a command every
period whatever the inputs do, and a silent stream is noticed by the watchdog within one
tick of `stale_after`. A headset pose does not wait for the next slot: its arrival wakes
the loop, which runs one extra tick at once (`pose_ticks`), so the pose becomes a joint
command in well under a period. Each tick uses only the newest pose, so a burst never
builds a backlog, and every tick's limits use the time since the previous tick (never
more than a period), so extra ticks never let the arm move faster than the limits.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass

import numpy as np

from robograsp.actions import YAW_LIMIT, tool_orientation, wrist_yaw
from robograsp.control.ik import IKController
from robograsp.errors import ConfigError, RoboGraspError
from robograsp.geometry import FloatArray, Pose, rotation_angle
from teleop_app.devices.robot import ArmPort
from teleop_app.teleop.clutch import Calibration, Clutch
from teleop_app.teleop.safety import SafetyConfig, SafetyFilter
from teleop_app.teleop.xr_input import XRInput
from teleop_app.teleop.xr_messages import SQUEEZE, TRIGGER
from teleop_app.timing import FixedRate, RateMeter

PRESS = 0.5


@dataclass(frozen=True)
class Plan:
    """The current action of a planned source below the operator (a policy run,
    teleop_app/policy_run/): tool position (3,) [m] (None: planning, nothing to follow
    yet), gripper 0..1, when it became current (time.monotonic() [s]), how long it
    holds [s] and the wrist yaw [rad] (0 in the top-down layout; followed only in a
    wrist-yaw task). A take-over by the headset or gizmo latches per `generation`: the
    loop ignores that plan from then on, and only a new generation (a resume) follows
    again."""

    pos: FloatArray | None
    gripper: float
    stamp: float
    period: float
    generation: int
    yaw: float = 0.0


@dataclass(frozen=True)
class LoopConfig:
    """realtime_priority: run the loop thread under SCHED_FIFO at this priority (1-99; 0:
    normal scheduling). Other work on the machine (a browser rendering the dashboard, a
    training job) then cannot delay a tick; without the permission (CAP_SYS_NICE or an
    rtprio limit) the loop runs normally and `scheduling` says why.

    wrist_yaw: the starting task's actions carry the wrist yaw (robograsp/actions.py
    TOP_DOWN_YAW): the headset's controller roll turns the wrist (teleop/clutch.py), a
    plan's yaw is followed, and the gizmo keeps the current yaw. Off, every target is
    top-down. A scene reset to another task changes it (`ControlLoop.set_wrist_yaw`)."""

    rate_hz: float = 200.0
    motion_scale: float = 1.0
    follow_rotation: bool = False
    wrist_yaw: bool = False
    realtime_priority: int = 0
    # Answer each headset pose at once (an extra tick) instead of at the next slot.
    pose_ticks: bool = True

    def __post_init__(self) -> None:
        if not 50.0 <= self.rate_hz <= 1000.0:
            raise ConfigError(f"control rate must be 50..1000 Hz, got {self.rate_hz}")
        if not 0 <= self.realtime_priority <= 99:
            raise ConfigError(f"--loop-priority must be 0..99, got {self.realtime_priority}")


MIN_SLEEP_S = 1e-4
MIN_TICK_S = 1e-4  # [s] the shortest dt a tick's limits use


def set_realtime(priority: int) -> str:
    """Put the calling thread under SCHED_FIFO (Linux: pid 0 = this thread only); returns
    what it runs under, for the status."""
    if priority <= 0:
        return "normal"
    if not hasattr(os, "sched_setscheduler"):
        return "normal (no SCHED_FIFO on this OS)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return (f"normal (SCHED_FIFO {priority} refused: {exc.strerror}; grant CAP_SYS_NICE "
                "or an rtprio limit)")
    return f"SCHED_FIFO {priority}"


@dataclass(frozen=True)
class LoopStatus:
    """A consistent snapshot for the dashboard and /api/status."""

    target: Pose
    gripper: float
    engaged: bool
    source: str
    safety_state: str
    loop_hz: float
    ik_error_mm: float
    latency_ms_p50: float
    latency_ms_p99: float
    rejected_jumps: int
    jitter_ms_p99: float  # how late ticks started, over the last 2000 or fewer [ms]
    tick_ms_p99: float  # how long a tick's work took, same window [ms]
    skipped_slots: int  # ticks given up since start because the loop was > 1 period behind
    link_ms_p99: float = 0.0  # loop process -> robot.command in the app [ms] (0 in-process)
    # A headset pose's arrival on the server -> the joint command it gave handed to the
    # robot (in-process: the same as latency) [ms].
    pose_to_command_ms_p50: float = 0.0
    pose_to_command_ms_p99: float = 0.0
    pose_ticks: int = 0  # extra ticks run at once for an arriving pose, since start
    poses_answered: int = 0  # headset poses that each gave a joint command, since start


class ControlLoop:
    """Owns the commanded target; sources propose, the safety filter disposes."""

    def __init__(self, robot: ArmPort, ik: IKController, xr: XRInput, safety: SafetyConfig,
                 config: LoopConfig | None = None) -> None:
        self.robot = robot
        self.ik = ik
        self.xr = xr
        self.config = config or LoopConfig()
        self.calibration = Calibration.default()
        # Every target keeps the wrist top-down in this arm's own tool-site frame (turned
        # about base z only, in a wrist-yaw task).
        self._down = robot.spec.tool_down
        self.wrist_yaw = self.config.wrist_yaw  # follows the task (set_wrist_yaw)
        self.clutch = Clutch(self.config.motion_scale, self.config.follow_rotation,
                             turn_wrist=self._down if self.wrist_yaw else None)
        state = robot.read_state()
        ik.reset(state.q)
        start = Pose.make(state.ee_pose.pos, self._orientation_from(state.ee_pose.quat))
        self.safety = SafetyFilter(safety, start)
        self.gripper = 0.0
        self.source = "none"
        self.allow_engage = True  # cleared by the app to refuse engaging
        self._plan: Plan | None = None  # set by a policy run; the operator wins
        self._taken_over = -1  # the plan generation the operator took over from
        self.arm_lost = not robot.ready  # re-seed from the arm's state once it is ready
        self._lock = threading.Lock()
        self._gizmo_target: Pose | None = None
        self._gizmo_gripper: float | None = None
        self._last_frame_used: float | None = None
        self._xr_source = ""  # the client whose frames the clutch is anchored to
        self._latencies: list[float] = []
        self._rate = RateMeter()
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self.ticks = 0
        self.scheduling = "not started"
        self.ik_error = 0.0
        self.jitter_ms: list[float] = []
        self.tick_ms: list[float] = []
        self._schedule: FixedRate | None = None
        self._last_tick: float | None = None  # time.monotonic() of the previous tick
        self.pose_ticks = 0
        self.poses_answered = 0
        self._pose = threading.Event()  # set when a pose arrives (in-process loop)

    # --- inputs from the dashboard ------------------------------------------------------
    def _orientation_from(self, measured: FloatArray) -> FloatArray:
        """The target orientation to start from, given the tool's measured one: top-down,
        at the measured wrist yaw (within the actions' range) in a wrist-yaw task."""
        if not self.wrist_yaw:
            return self._down
        yaw = float(np.clip(wrist_yaw(measured, self._down), -YAW_LIMIT, YAW_LIMIT))
        return tool_orientation(self._down, yaw)

    def set_gizmo_target(self, position: FloatArray) -> None:
        # The gizmo moves the tool, never turns it: it keeps the commanded orientation
        # (top-down, or the wrist yaw the operator or a policy last set).
        with self._lock:
            self._gizmo_target = Pose.make(position, self.safety.commanded.quat)

    def jog(self, delta: FloatArray) -> None:
        """Move the target by `delta` (3,) [m, base frame] from where it is now."""
        with self._lock:
            base = self._gizmo_target.pos if self._gizmo_target is not None else (
                self.safety.commanded.pos)
            self._gizmo_target = Pose.make(base + np.asarray(delta, dtype=np.float64),
                                           self.safety.commanded.quat)

    def set_wrist_yaw(self, enabled: bool) -> None:
        """The task changed (a scene reset to another task): whether its actions carry
        the wrist yaw. Takes effect from the resync that follows, which starts the target
        from the arm (at home: top-down)."""
        with self._lock:
            self.wrist_yaw = bool(enabled)
            self.clutch.release()
            self.clutch.turn_wrist = self._down if self.wrist_yaw else None

    def turn(self, delta: float) -> None:
        """Turn the wrist by `delta` [rad] about base z from the target it has now (within
        the actions' yaw range); a no-op where the task holds the wrist top-down."""
        if not self.wrist_yaw:
            return
        with self._lock:
            base = self._gizmo_target if self._gizmo_target is not None else self.safety.commanded
            yaw = float(np.clip(wrist_yaw(base.quat, self._down) + delta, -YAW_LIMIT, YAW_LIMIT))
            self._gizmo_target = Pose.make(base.pos, tool_orientation(self._down, yaw))

    def nudge_gripper(self, delta: float) -> None:
        with self._lock:
            current = self._gizmo_gripper if self._gizmo_gripper is not None else self.gripper
            self._gizmo_gripper = float(np.clip(current + delta, 0.0, 1.0))

    def set_gripper(self, value: float) -> None:
        with self._lock:
            self._gizmo_gripper = float(np.clip(value, 0.0, 1.0))

    def calibrate_from_head(self) -> bool:
        latest = self.xr.latest()
        if latest is None or latest.frame.head is None:
            return False
        self.set_calibration(Calibration.from_head(latest.frame.head.quat))
        return True

    def set_calibration(self, calibration: Calibration) -> None:
        with self._lock:
            self.calibration = calibration
            self.clutch.release()

    def set_plan(self, plan: Plan | None) -> None:
        """A policy run's current action, or None when none runs (see `Plan`)."""
        with self._lock:
            self._plan = plan

    def taken_over(self, generation: int) -> bool:
        """Whether the operator has driven while plan `generation` was set."""
        return self._taken_over == generation

    # --- what the app reads -------------------------------------------------------------
    @property
    def commanded(self) -> Pose:
        """The target the safety filter let through last (what the arm is sent)."""
        return self.safety.commanded

    @property
    def engaged(self) -> bool:
        """Whether the headset clutch is held."""
        return self.clutch.engaged

    def resync(self) -> None:
        """Re-seed IK and the safety filter from the arm (after a scene reset)."""
        with self._lock:
            self._resync_locked()
            self.gripper = 0.0

    def _resync_locked(self) -> None:
        state = self.robot.read_state()
        self.ik.reset(state.q)
        self.safety.reset(Pose.make(state.ee_pose.pos, self._orientation_from(state.ee_pose.quat)))
        self.clutch.release()
        self._gizmo_target = None
        self._gizmo_gripper = None

    # --- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        self._running.set()
        if self.config.pose_ticks:
            self.xr.on_frame = lambda _frame: self._pose.set()
        self._thread = threading.Thread(target=self._run, name="control-loop", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running.clear()
        if self.config.pose_ticks:
            self.xr.on_frame = None  # start() handed it our wake-up
        self._pose.set()  # end a wait for a pose at once
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def _wait_for_pose(self, timeout: float) -> bool:
        """Wait up to `timeout` [s]; True if a pose arrived meanwhile (the loop process
        waits on its pipe instead: loop_child.py)."""
        if not self._pose.wait(timeout):
            return False
        self._pose.clear()
        return self._running.is_set()

    def _run(self) -> None:
        self.scheduling = set_realtime(self.config.realtime_priority)
        # A real-time thread that fell behind must still yield: never a busy core.
        min_sleep = MIN_SLEEP_S if self.scheduling.startswith("SCHED_FIFO") else 0.0
        rate = self._schedule = FixedRate(self.config.rate_hz, min_sleep=min_sleep)
        while self._running.is_set():
            self.jitter_ms.append(rate.lateness() * 1000.0)
            self._timed_tick(rate.period, scheduled=True)
            if len(self.jitter_ms) > 2000:
                del self.jitter_ms[:1000]
                del self.tick_ms[:1000]
            delay = rate.advance()
            if not self.config.pose_ticks:
                time.sleep(delay)
                continue
            # Until the next slot, answer each arriving pose at once.
            deadline = time.monotonic() + delay
            while self._running.is_set():
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not self._wait_for_pose(remaining):
                    break
                self.pose_ticks += 1
                self._timed_tick(rate.period, scheduled=False)

    def _timed_tick(self, period: float, scheduled: bool) -> None:
        start = time.monotonic()
        # The time since the last tick, never more than a period: a late tick does not
        # catch up, and an extra tick moves the arm only as far as its share of time.
        last = self._last_tick
        dt = period if last is None else min(period, max(start - last, MIN_TICK_S))
        self._last_tick = start
        try:
            self.tick(dt, start, scheduled=scheduled)
        except RoboGraspError:
            self.safety.hold("error")
        self.tick_ms.append((time.monotonic() - start) * 1000.0)

    # --- one tick -----------------------------------------------------------------------
    def _xr_desired(self, now: float) -> tuple[Pose | None, float | None, float, float | None]:
        """From the headset: desired target, gripper, the pose's age [s], and the arrival
        time of the pose if this is the first tick to use it (for the latency figure)."""
        received = self.xr.latest()
        controller = received.frame.controllers.get(self.xr.hand) if received else None
        if received is None or controller is None:
            self.clutch.release()
            return None, None, 0.0, None
        if received.source != self._xr_source:
            # Another operator's headset: its hand is elsewhere, so re-anchor (a grip
            # already held on it engages afresh below, without a jump).
            self._xr_source = received.source
            self.clutch.release()
        age = now - received.sent_at  # from when it was sent: delays on the way count
        if age > self.safety.config.stale_after:
            if self.clutch.engaged:
                self.clutch.release()  # re-engaging re-anchors: no jump when it resumes
            return None, None, age, None
        hand_pos = self.calibration.vector(controller.pose.pos)
        hand_rot = self.calibration.rotation_matrix(controller.pose.quat)
        squeezed = controller.button(SQUEEZE) > PRESS
        if squeezed and not self.clutch.engaged and self.allow_engage:
            self.clutch.engage(hand_pos, hand_rot, self.safety.commanded)
            # The headset takes over: the gizmo follows it, and on release the gripper
            # keeps the trigger's last value instead of jumping back to the slider's.
            self._gizmo_target = None
            self._gizmo_gripper = None
        elif not squeezed and self.clutch.engaged:
            self.clutch.release()
        if not self.clutch.engaged:
            return None, None, age, None
        fresh = received.received if self._last_frame_used != received.received else None
        self._last_frame_used = received.received
        return self.clutch.target(hand_pos, hand_rot), controller.button(TRIGGER), age, fresh

    def tick(self, dt: float, now: float | None = None, scheduled: bool = True) -> None:
        """One control period: choose the desired target, filter it, solve IK, command.
        scheduled=False: an extra tick for an arriving pose (not counted in the rate)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            if not self.robot.ready:
                self._offline(now, scheduled)
                return
            if self.arm_lost:
                # Back: start from where the arm is now (a restarted node may be elsewhere),
                # keeping the gripper command so a held object stays held.
                self._resync_locked()
                self.arm_lost = False
            desired, gripper, age, fresh = self._xr_desired(now)
            source = "xr" if desired is not None else "none"
            if desired is None and self._gizmo_target is not None and self.allow_engage:
                desired, age, source = self._gizmo_step_towards(self._gizmo_target), 0.0, "gizmo"
            plan = self._plan
            if plan is not None and desired is not None:
                self._taken_over = plan.generation  # the operator drives: a take-over
            elif (plan is not None and plan.pos is not None
                  and plan.generation != self._taken_over):
                # Like the gizmo, a plan: fed on the way so only glitches count as jumps.
                # A learnt yaw is untrusted like a learnt position: held to the actions' range.
                yaw = float(np.clip(plan.yaw, -YAW_LIMIT, YAW_LIMIT)) if self.wrist_yaw else 0.0
                desired = self._gizmo_step_towards(
                    Pose.make(plan.pos, tool_orientation(self._down, yaw)))
                gripper, source = plan.gripper, "policy"
                age = max(0.0, now - plan.stamp - plan.period)  # held past its period: stale
                self._gizmo_gripper = None  # a take-over keeps the policy's gripper
            if not self.allow_engage:
                self.clutch.release()
                desired = None
            if gripper is None:
                gripper = self._gizmo_gripper if self._gizmo_gripper is not None else self.gripper
            commanded = self.safety.step(desired, dt, age)
            if source == "gizmo" and self._gizmo_target is not None and np.linalg.norm(
                    self._gizmo_target.pos - commanded.pos) < 1e-4 and rotation_angle(
                    self._gizmo_target.quat, commanded.quat) < 1e-3:
                self._gizmo_target = None  # reached (and turned, for a wrist turn): hold
            self.gripper = float(gripper)
            self.source = source
            q = self.ik.step(commanded, dt)
            self._command(q, self.gripper, fresh)
            if fresh is not None:
                self.poses_answered += 1
                self._latencies.append(time.monotonic() - fresh)
                if len(self._latencies) > 2000:
                    del self._latencies[:1000]
            self.ik_error = self.ik.position_error(commanded)
            self.ticks += 1
        if scheduled:
            self._rate.tick(now)

    def _command(self, q: FloatArray, gripper: float, answers: float | None) -> None:
        """answers: the arrival time of the pose this command is the first to follow."""
        self.robot.command(q, gripper)

    def _offline(self, now: float, scheduled: bool = True) -> None:
        """The arm is missing or stale: disengage, forget pending targets, send nothing."""
        self.clutch.release()
        self._gizmo_target = None
        self.safety.hold("arm offline")
        self.source = "none"
        self.arm_lost = True
        if scheduled:
            self._rate.tick(now)

    def _gizmo_step_towards(self, target: Pose) -> Pose:
        # A dragged gizmo may be far from the arm, legitimately; feed the filter a point
        # on the way so the jump rejection (meant for stream glitches) does not fire.
        delta = target.pos - self.safety.commanded.pos
        limit = 0.5 * self.safety.config.jump_threshold
        dist = float(np.linalg.norm(delta))
        if dist <= limit:
            return target
        return Pose.make(self.safety.commanded.pos + delta * (limit / dist), target.quat)

    def status(self) -> LoopStatus:
        # Copies under the lock, statistics after: the tick waits on this lock, and a
        # status reader may be preempted mid-percentile.
        with self._lock:
            lat = self._latencies[-500:]
            jitter, work = list(self.jitter_ms), list(self.tick_ms)
            target, gripper, engaged = self.safety.commanded, self.gripper, self.clutch.engaged
            source, stats = self.source, self.safety.stats
            safety_state, rejected = stats.state, stats.rejected_jumps
            ik_error = self.ik_error
        lat_ms = np.array(lat) * 1000.0 if lat else np.zeros(1)
        return LoopStatus(
            target=target, gripper=gripper, engaged=engaged, source=source,
            safety_state=safety_state, loop_hz=self._rate.rate(),
            ik_error_mm=ik_error * 1000.0,
            latency_ms_p50=float(np.percentile(lat_ms, 50)),
            latency_ms_p99=float(np.percentile(lat_ms, 99)),
            rejected_jumps=rejected,
            jitter_ms_p99=float(np.percentile(jitter, 99)) if jitter else 0.0,
            tick_ms_p99=float(np.percentile(work, 99)) if work else 0.0,
            skipped_slots=self._schedule.skipped if self._schedule is not None else 0,
            pose_to_command_ms_p50=float(np.percentile(lat_ms, 50)),
            pose_to_command_ms_p99=float(np.percentile(lat_ms, 99)),
            pose_ticks=self.pose_ticks, poses_answered=self.poses_answered,
        )
