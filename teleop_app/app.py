"""The teleop app: wires robot, cameras, headset, control loop, recorder and dashboard.

    XR page ─ws─► XRServer ─► XRInput ─► ControlLoop (clutch ► safety ► IK) ─► Robot
                     └► bus (teleop/pose)      ▲ gizmo / gripper (dashboard)
                                    (the loop runs in its own process: control/process.py)
    CameraRig snapshots ─► Recorder (writer thread) ─► recordings/*.hdf5
                        └► Dashboard (3D twin, camera feeds, status)

Robot and CameraRig are the app's adapters around whichever arm driver and camera source
--robot and --cameras name (teleop_app/devices/, robograsp/hardware/registry.py).
"""

from __future__ import annotations

import gc
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from robograsp.bus.session import open_session
from robograsp.control.ik import IKController
from robograsp.detection.detector import GraspDetector
from robograsp.errors import RoboGraspError
from robograsp.http_guard import HostRule
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.scene import SceneConfig
from robograsp.tasks.registry import get_task
from teleop_app.config import AppConfig
from teleop_app.control.loop import ControlLoop, LoopConfig
from teleop_app.control.process import LoopProcess
from teleop_app.devices import DeviceContext, build_rig, build_robot
from teleop_app.devices.rig import CameraRig
from teleop_app.devices.robot import Robot
from teleop_app.jobs.api import JobsAPI
from teleop_app.jobs.manager import JobManager
from teleop_app.perception.live_detector import LiveDetector
from teleop_app.perception.overlay import camera_views
from teleop_app.perception.prompt import PromptBox, prompt_at
from teleop_app.policy_run.runner import PolicyRunner
from teleop_app.recording.recorder import Recorder
from teleop_app.recording.recovery import quarantine_abandoned
from teleop_app.recording.session import SAVE_WAIT_S, RecordingSession
from teleop_app.security import AccessPolicy
from teleop_app.server import viser_gate
from teleop_app.server.certs import ensure_certificate, lan_ip
from teleop_app.server.dashboard_proxy import DashboardProxy
from teleop_app.server.xr_server import XRServer, make_ssl_context
from teleop_app.server.xr_video import XRVideo
from teleop_app.teleop.keyboard import KEYMAP, KeyPress, PointAt
from teleop_app.teleop.operator import OperatorSeat
from teleop_app.teleop.pose_bus import PosePublisher, PoseSubscriber
from teleop_app.teleop.xr_input import XRInput
from teleop_app.timing import GCPauses

SWITCH_INTERVAL = 0.0005  # [s]


class TeleopApp:
    def __init__(self, cfg: AppConfig) -> None:
        self.bus: zenoh.Session | None = None
        try:
            self._build(cfg)
        except BaseException:
            if self.bus is not None:  # an open session keeps the interpreter from exiting
                self.bus.close()
            raise

    def _build(self, cfg: AppConfig) -> None:
        self.cfg = cfg
        # Weights first (safe loading; refused weights stop start-up before any device,
        # thread or child process exists to be torn down).
        detector = GraspDetector(cfg.detector) if cfg.detector is not None else None
        spec = load_robot_spec(cfg.robot)
        scene = SceneConfig(image_width=cfg.image_width, image_height=cfg.image_height)
        # One zenoh session for the whole app (robot, cameras, pose stream), owned here.
        bus = cfg.bus_config()
        if cfg.uses_bus:
            self.bus = open_session(bus)
        # The chosen kinds, built through the one factory (teleop_app/devices.py).
        ctx = DeviceContext(spec, cfg.task, cfg.target, cfg.seed, scene, cfg.fps, self.bus,
                            bus.keys if self.bus is not None else None, cfg.arm,
                            cfg.device_options)
        # Every robot holds a twin: the scene itself, or a mirror of the measured arm.
        self.robot: Robot = build_robot(cfg.robot_kind, ctx)
        self.robot.connect()
        self.rig: CameraRig = build_rig(cfg.camera_kind, self.robot, ctx)
        self.xr = XRInput(on_button=self._on_xr_button)
        self.safety_config = cfg.safety
        loop_config = LoopConfig(rate_hz=cfg.control_hz, realtime_priority=cfg.loop_priority,
                                 pose_ticks=cfg.pose_ticks,
                                 wrist_yaw="yaw" in get_task(cfg.task).action_layout)
        self.loop: ControlLoop | LoopProcess
        if cfg.loop_process:
            self.loop = LoopProcess(self.robot, cfg.robot, self.xr, self.safety_config,
                                    loop_config)
        else:
            self.loop = ControlLoop(self.robot, IKController(spec), self.xr,
                                    self.safety_config, loop_config)
        self.live: LiveDetector | None = None
        if detector is not None:
            self.live = LiveDetector(detector, lambda: self.robot.twin.task.class_names)
            self.rig.add_listener(self.live.on_snapshot)
        # Unfinished episodes a crash left behind go to quarantine/ before anything records.
        self.recovery = quarantine_abandoned(cfg.out)
        # The operator's episodes, prompt box and status line (recording/session.py).
        self.session = RecordingSession(cfg.out, self.robot, self.loop, self.rig, self.live,
                                        cfg.seed, message=self.recovery.notice)
        self.rig.add_listener(self.session.on_snapshot)
        self.rig.add_listener(self.session.recorder.on_snapshot)
        self.policy = AccessPolicy(cfg.host, cfg.token)
        ssl_context = None
        if not cfg.xr_http:
            ssl_context = make_ssl_context(*ensure_certificate(cfg.cert_dir, cfg.host))
        self.pose_out = PosePublisher(self.bus, bus.keys) if self.bus is not None else None
        # One operator at a time over headsets, keyboard pages, dashboard tabs and the bus.
        self.seat = OperatorSeat()
        self.pose_in = (PoseSubscriber(self.bus, bus.keys, self.xr, self.seat)
                        if self.bus is not None and cfg.pose_from_bus else None)
        # Jobs read and write only inside these roots (teleop_app/jobs/confine.py).
        self.jobs = JobManager(cfg.jobs_folder, cfg.max_jobs, recordings=cfg.out,
                               data_roots=cfg.data_roots)
        self.hosts = HostRule(cfg.host, cfg.allow_hosts)  # who may call us by which name
        # The cameras in the headset (/video), annotated as on the dashboard.
        # During a policy run, its plan too (the runner is built below; read per frame).
        self.video = XRVideo(lambda snap: camera_views(
            snap, self.live.latest() if self.live is not None else None,
            self.robot.twin.task.class_names, self.session.prompt,
            self.runner.intent(), self.rig.intrinsics("front"),
            oriented="yaw" in self.robot.twin.task.action_layout))
        self.rig.add_listener(self.video.on_snapshot)
        self.xr_server = XRServer(cfg.host, cfg.xr_port, self.policy, self.xr, self.status,
                                  ssl_context, on_key=self._on_key, on_pose=self.pose_out,
                                  routes=(JobsAPI(self.jobs).register, self.video.register),
                                  seat=self.seat, hosts=self.hosts, on_point=self._on_point)
        # Closed-loop policy runs (policy_run/): one more source of the control loop.
        self.runner = PolicyRunner(self.session, self.loop, self.robot, self.rig, self.live)
        self.gc_pauses = GCPauses()
        self.dashboard: Any = None
        self.proxy: DashboardProxy | None = None

    # --- lifecycle ----------------------------------------------------------------------
    def start(self, dashboard: bool = True) -> None:
        # Physics, control, cameras, recorder and servers share one GIL; the default 5 ms
        # switch interval would add up to 5 ms of latency per hand-off to the control loop.
        sys.setswitchinterval(SWITCH_INTERVAL)
        if self.live is not None:
            self.live.start()
        self.rig.start()
        self.loop.start()
        self.jobs.start()
        self.xr_server.start()
        if dashboard:
            from teleop_app.dashboard.dashboard import Dashboard
            from teleop_app.dashboard.inputs import ClientFrameCheck

            # viser has no authentication: in every mode it listens on an internal
            # loopback port that answers the proxy only (server/viser_gate.py), and the
            # proxy, which checks Host, Origin and the token, owns --host:--port.
            viser_gate.install()
            self.dashboard = Dashboard(self._dashboard_parts(), "127.0.0.1", 0)
            viser_gate.verify(self.dashboard.port)
            self.proxy = DashboardProxy(self.cfg.host, self.cfg.port, self.dashboard.port,
                                        self.policy, self.hosts,
                                        check=ClientFrameCheck(self.dashboard.server))
            self.proxy.start()
        # A full collection rescans every object start-up made (models, MuJoCo, viser):
        # 160-180 ms with the GIL held, measured beside a training run, which a 200 Hz
        # loop would feel as 30+ lost ticks (docs/reliability.md). Frozen, those objects
        # are left out of every later scan.
        gc.collect()
        gc.freeze()
        self.gc_pauses.install()

    def stop(self) -> None:
        self.gc_pauses.remove()
        gc.unfreeze()  # an app started again in this process freezes afresh
        self.runner.stop()
        self.session.close()  # an unsaved episode is discarded, the writer process ends
        if self.proxy is not None:
            self.proxy.stop()
        if self.dashboard is not None:
            self.dashboard.stop()
        self.xr_server.stop()
        self.jobs.stop()
        self.loop.stop()
        self.rig.stop()
        if self.live is not None:
            self.live.stop()
        self.robot.disconnect()
        for part in (self.pose_in, self.pose_out):
            if part is not None:
                part.close()
        if self.bus is not None:
            self.bus.close()  # an open session keeps the interpreter from exiting

    def _dashboard_parts(self) -> Any:
        from teleop_app.dashboard.dashboard import DashboardParts

        return DashboardParts(session=self.session, loop=self.loop, robot=self.robot,
                              rig=self.rig, live=self.live, seat=self.seat, jobs=self.jobs,
                              runner=self.runner, safety=self.safety_config,
                              status=self.status, out=self.cfg.out)

    # --- URLs ---------------------------------------------------------------------------
    def urls(self) -> dict[str, str]:
        suffix = self.policy.url_suffix()
        host = self.cfg.host
        if host in ("0.0.0.0", "::", ""):
            host = lan_ip() or "127.0.0.1"
        port = self.cfg.port
        if self.dashboard is not None and self.proxy is None:
            port = self.dashboard.port  # viser moves to the next port when one is taken
        xr = f"{self.xr_server.scheme}://{host}:{self.cfg.xr_port}"
        return {"dashboard": f"http://{host}:{port}/{suffix}", "headset": f"{xr}/{suffix}",
                "keyboard": f"{xr}/keyboard{suffix}"}

    # --- recording (teleop_app/recording/session.py) -----------------------------------
    # Kept on the app for the CLI, the tests and scripts; the app's parts use the session.
    @property
    def recorder(self) -> Recorder:
        return self.session.recorder

    @property
    def message(self) -> str:
        return self.session.message

    @message.setter
    def message(self, text: str) -> None:
        self.session.message = text

    @property
    def prompt(self) -> PromptBox | None:
        return self.session.prompt

    def set_prompt(self, prompt: PromptBox | None) -> None:
        self.session.set_prompt(prompt)

    def start_recording(self, source: str = "teleop",
                        human: Callable[[], bool] | None = None) -> None:
        self.session.start_recording(source, human)

    def stop_and_save(self, outcome: str = "auto", wait: float = SAVE_WAIT_S) -> Path | None:
        return self.session.stop_and_save(outcome, wait)

    def discard(self) -> None:
        self.session.discard()

    def rerecord(self) -> None:
        self.session.rerecord()

    def toggle_recording(self) -> None:
        self.session.toggle_recording()

    def reset_scene(self, task: str | None = None, target: str | None = None) -> None:
        self.session.reset_scene(task, target)

    # --- headset buttons and keyboard page (on the event loop) --------------------------
    def _on_xr_button(self, name: str) -> None:
        if name == "a":
            self.session.toggle_recording()
        elif name == "b":
            self.session.discard()
        elif name == "thumbstick":  # the operator faces the robot's +x and clicks
            try:
                done = self.loop.calibrate_from_head()
            except RoboGraspError as exc:  # e.g. the loop process is gone
                self.session.notify(f"error: headset not calibrated: {exc}")
                return
            self.session.notify("headset calibrated" if done else "no headset pose yet")

    def _on_point(self, point: PointAt) -> None:
        """The operator's ray hit the headset's front panel with the trigger pulled: the
        detection under it becomes the prompt, as a click on the dashboard's feed does."""
        snapshot = self.rig.latest()
        if snapshot is None:
            self.session.notify("prompt: no camera frame yet")
            return
        width, height = self.rig.image_size("front")
        live = self.live.latest() if self.live is not None else None
        boxes = live.boxes if live is not None else snapshot.object_boxes
        u, v = point.x * width, point.y * height
        prompt = prompt_at(boxes, u, v, width, height)
        if prompt is None:
            self.session.notify(f"prompt: no detection at pixel ({u:.0f}, {v:.0f})")
            return
        self.session.set_prompt(prompt)
        names = self.robot.twin.task.class_names
        name = names[prompt.cls] if 0 <= prompt.cls < len(names) else str(prompt.cls)
        self.session.notify(f"prompt set from the headset: {name}")

    def _on_key(self, press: KeyPress) -> None:
        action, arg = KEYMAP[press.key]
        try:
            if action == "jog":
                self.loop.jog(np.array(arg))
            elif action == "gripper":
                self.loop.nudge_gripper(arg[0])
            elif action == "turn":
                if not self.loop.wrist_yaw:
                    self.session.notify(f"{self.robot.twin.task.name} holds the wrist "
                                        "top-down: Z / C turn it only in a wrist-yaw task")
                    return
                self.loop.turn(arg[0])
        except RoboGraspError as exc:  # a dead loop process: shown, the page stays connected
            self.session.notify(f"error: {exc}")
            return
        if action == "record":
            self.session.toggle_recording()
        elif action == "discard":
            self.session.discard()

    def _prompt_json(self, names: tuple[str, ...]) -> dict[str, Any] | None:
        prompt = self.session.prompt
        if prompt is None:
            return None
        name = names[prompt.cls] if 0 <= prompt.cls < len(names) else None
        return {**prompt.to_json(), "name": name}  # the headset's board shows the name

    # --- status -------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        ready = self.robot.ready  # before the state, as the loop's link reads them
        state = self.robot.read_state()
        loop = self.loop.status()
        rec = self.recorder.status()
        twin = self.robot.twin
        links = {**self.robot.link_status(), **self.rig.link_status()}
        return {
            "arm_connected": ready,
            "robot": self.robot.kind,
            "nodes": links,
            "camera_bad_frames": self.rig.bad_frames,  # refused bus frames, dropped
            "camera_last_bad_frame": self.rig.last_bad_frame,
            "arm_faults": list(state.faults),
            "ee_pos": [round(float(v), 5) for v in state.ee_pose.pos],
            "target_pos": [round(float(v), 5) for v in loop.target.pos],
            "gripper": round(max(0.0, state.gripper), 4),
            "gripper_command": round(loop.gripper, 4),
            "engaged": loop.engaged,
            "source": loop.source,
            "safety_state": loop.safety_state,
            "pose_hz": round(self.xr.rate.rate(), 1),
            # How much later than its sender's quickest the newest pose arrived: a pose
            # is stale from when it was sent (teleop/xr_input.py SenderClock).
            "pose_delay_ms": round(self.xr.delay_ms, 1),
            "xr_clients": self.xr_server.clients,
            **self.video.status(),  # xr_video_fps, xr_video_age_ms_p50, xr_video_clients
            "control": self.seat.view(),
            # Messages dropped on an open connection: XR frames that fail their schema,
            # bus poses, and dashboard frames no widget of the page could send.
            "rejected_messages": self.xr_server.rejected + (
                self.pose_in.rejected if self.pose_in is not None else 0) + (
                self.proxy.rejected if self.proxy is not None else 0),
            "rejected_jumps": loop.rejected_jumps,
            # Requests turned away at the door: browser rules (403) and, at the dashboard
            # proxy, a missing token (401). A count that climbs means someone is knocking.
            "refused_requests": self.xr_server.refused + (
                self.proxy.refused if self.proxy is not None else 0),
            "loop_hz": round(loop.loop_hz, 1),
            "ik_error_mm": round(loop.ik_error_mm, 3),
            "latency_ms_p50": round(loop.latency_ms_p50, 3),
            "latency_ms_p99": round(loop.latency_ms_p99, 3),
            "loop_jitter_ms_p99": round(loop.jitter_ms_p99, 3),
            "loop_tick_ms_p99": round(loop.tick_ms_p99, 3),
            "loop_skipped_slots": loop.skipped_slots,
            "gc_full_collections": self.gc_pauses.count,
            "gc_full_pause_ms_last": round(self.gc_pauses.last_ms, 2),
            "gc_full_pause_ms_max": round(self.gc_pauses.max_ms, 2),
            "loop_scheduling": self.loop.scheduling,
            "loop_link_ms_p99": round(loop.link_ms_p99, 3),
            # A headset pose's arrival -> the joint command it gave handed to the robot.
            "pose_to_command_ms_p50": round(loop.pose_to_command_ms_p50, 3),
            "pose_to_command_ms_p99": round(loop.pose_to_command_ms_p99, 3),
            "loop_pose_ticks": loop.pose_ticks,
            "loop_pid": self.loop.pid if isinstance(self.loop, LoopProcess) else None,
            "recording": rec.recording,
            "frames": rec.frames,
            "dropped_frames": rec.dropped,
            "episode_seconds": round(rec.seconds, 2),
            "episodes_saved": rec.saved,
            "last_saved": str(rec.last_saved) if rec.last_saved else None,
            "error": rec.error,
            "recorder_state": rec.state,  # "writer stalled" when the writer stops answering
            "writer_stalled": rec.writer_stalled,
            "writer_pid": self.recorder.writer_pid,
            "recovery": self.recovery.to_json(),
            "message": self.session.message,
            "task": twin.task.name,
            "target": twin.target,
            "realtime_factor": round(self.robot.realtime_factor, 3),
            "detector_hz": round(self.live.rate.rate(), 1) if self.live else None,
            "detector_box": [round(float(v), 4) for v in self.live.best_box()]
            if self.live else None,
            "prompt": self._prompt_json(twin.task.class_names),
            "policy_run": self.runner.status(),
            "time": time.time(),
        }
