"""The Viser dashboard: the twin in 3D, camera feeds, teleop status and recording panel.

A single update thread refreshes the 3D twin at `SCENE_HZ`, the camera feeds at up to
`FEED_HZ` (recording keeps the cameras' full rate; every feed update is encoded and sent to
every tab, so previews need not match it), and the status text at `STATUS_HZ`. GUI
callbacks only call into the parts the app hands over (DashboardParts: the recording session,
the control loop, the runner...); they never touch the robot or the disk themselves.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from robograsp.actions import wrist_yaw
from robograsp.errors import RoboGraspError
from robograsp.tasks.registry import TASKS
from teleop_app.dashboard.control_panel import ControlPanel
from teleop_app.dashboard.jobs_panel import JobsPanel
from teleop_app.dashboard.policy_panel import PolicyPanel
from teleop_app.dashboard.prompt_view import PromptView
from teleop_app.dashboard.replay import EpisodePlayer
from teleop_app.dashboard.scene_view import TwinSceneView, add_workspace_box
from teleop_app.perception.overlay import draw_detections
from teleop_app.recording.session import OUTCOMES, RecordingSession
from teleop_app.timing import FixedRate

if TYPE_CHECKING:
    from teleop_app.control.loop import ControlLoop
    from teleop_app.control.process import LoopProcess
    from teleop_app.devices.rig import CameraRig
    from teleop_app.devices.robot import Robot
    from teleop_app.jobs.manager import JobManager
    from teleop_app.perception.live_detector import LiveDetector
    from teleop_app.policy_run.runner import PolicyRunner
    from teleop_app.teleop.operator import OperatorSeat
    from teleop_app.teleop.safety import SafetyConfig

SCENE_HZ = 30.0
FEED_HZ = 15.0
STATUS_HZ = 5.0
# [tab-updates/s] of the 3D twin, shared by every open tab. Each moved body is a message
# serialised per tab in this process, and that Python time is taken from the control
# loop's GIL: with 5 tabs on 2 cores the loop skipped 5.5 slots a second with the view at
# 30 Hz, 1.3 at 5 Hz (docs/reliability.md). Past two tabs the view slows down instead.
SCENE_TAB_BUDGET = 60.0


def scene_every(tabs: int) -> int:
    """Update the 3D twin on every n-th dashboard tick (ticks run at SCENE_HZ)."""
    return max(1, math.ceil(tabs * SCENE_HZ / SCENE_TAB_BUDGET))


@dataclass(frozen=True)
class DashboardParts:
    """What the dashboard shows and drives, handed over one by one (never the app): the
    recording session (episodes, prompt, status line), the control loop (gizmo, gripper,
    calibration), the robot's twin for the 3D view, the cameras and live detector for the
    feeds, the operator seat, the jobs and the policy runner for their panels."""

    session: RecordingSession
    loop: ControlLoop | LoopProcess
    robot: Robot
    rig: CameraRig
    live: LiveDetector | None
    seat: OperatorSeat
    jobs: JobManager
    runner: PolicyRunner
    safety: SafetyConfig
    status: Callable[[], dict[str, Any]]
    out: Path  # the recordings folder (jobs and policy runs look beside it)


class Dashboard:
    def __init__(self, parts: DashboardParts, host: str, port: int) -> None:
        self.parts = parts
        self.server = viser.ViserServer(host=host, port=port, label="RoboGrasp teleop",
                                        verbose=False)
        self.port = self.server.get_port()
        self.server.scene.set_up_direction("+z")
        self.server.scene.add_grid("/grid", width=2.0, height=2.0, cell_size=0.1,
                                   position=(0.3, 0.0, -0.021))
        cfg = parts.safety
        add_workspace_box(self.server, cfg.workspace_min, cfg.workspace_max)
        self._twin = parts.robot.twin
        self.view = TwinSceneView(self.server, self._twin.model)
        self._dragging = False
        self._reverting = False  # a shared input is being put back from here, not by a user
        # Before the GUI: a tab that connects gets its Control folder first.
        self.control = ControlPanel(self.server, parts.seat)
        self._build_gui()
        self._last_snapshot_time = -1.0
        self.scene_updates = 0
        self._running = threading.Event()
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="dashboard", daemon=True)
        self._thread.start()

    # --- GUI ----------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui, p = self.server.gui, self.parts
        session, loop = p.session, p.loop
        twin = p.robot.twin
        gated = self._gated  # motion input: the operator's only (see control_panel)
        self.gizmo = self.server.scene.add_transform_controls(
            "/target", scale=0.12, disable_rotations=True,
            position=tuple(loop.commanded.pos))
        self.gizmo.on_update(self._on_gizmo)

        with gui.add_folder("Cameras"):
            blank = np.zeros((twin.config.image_height, twin.config.image_width, 3), np.uint8)
            self.images = {c: gui.add_image(blank, label=c, format="jpeg", jpeg_quality=80)
                           for c in twin.cameras}
        self.prompt_view = PromptView(self.server, session, p.robot, twin.config.image_width,
                                      twin.config.image_height)
        with gui.add_folder("Task"):
            self.task_dd = gui.add_dropdown("Task", list(TASKS), initial_value=twin.task.name)
            self.target_dd = gui.add_dropdown("Target", list(twin.task.target_names),
                                              initial_value=twin.target)
            reset = gui.add_button("Reset scene", icon="refresh")
            self.task_dd.on_update(gated(self._on_task, self._revert_task))
            self.target_dd.on_update(gated(lambda: self._guard(
                lambda: session.reset_scene(self.task_dd.value, self.target_dd.value)),
                self._revert_task))
            reset.on_click(gated(lambda: self._guard(session.reset_scene)))
        with gui.add_folder("Teleop"):
            self.status_md = gui.add_markdown("starting…")
            self.gripper = gui.add_slider("Gripper", min=0.0, max=1.0, step=0.01,
                                          initial_value=0.0)
            self.gripper.on_update(gated(
                lambda: loop.set_gripper(self.gripper.value),
                lambda: self._revert(self.gripper, round(float(loop.gripper), 2))))
            # Wrist-yaw tasks only (pick_cup_yaw): turns the wrist to the set angle, as the
            # headset's roll and the keyboard's Z / C do; disabled in top-down tasks.
            self.wrist = gui.add_slider("Wrist yaw (deg)", min=-90.0, max=90.0, step=1.0,
                                        initial_value=0.0, disabled=not loop.wrist_yaw)
            self.wrist.on_update(gated(self._on_wrist,
                                       lambda: self._revert(self.wrist, self._wrist_deg())))
            calibrate = gui.add_button("Calibrate headset (face forward)")
            calibrate.on_click(gated(lambda: self._note(
                "headset calibrated" if loop.calibrate_from_head()
                else "no headset pose yet")))
        with gui.add_folder("Recording"):
            self.rec_md = gui.add_markdown("idle")
            self.outcome = gui.add_dropdown("Outcome", list(OUTCOMES),
                                            initial_value="auto",
                                            hint="auto: the twin's success check")
            self.start_btn = gui.add_button("Start recording", color="red", icon="player-record")
            self.stop_btn = gui.add_button("Stop + Save", icon="device-floppy")
            self.discard_btn = gui.add_button("Discard", icon="trash")
            self.rerecord_btn = gui.add_button("Re-record", icon="refresh")
            self.start_btn.on_click(lambda _: self._guard(session.start_recording))
            self.stop_btn.on_click(lambda _: self._guard(
                lambda: session.stop_and_save(self.outcome.value, wait=0.0)))  # never waits
            self.discard_btn.on_click(lambda _: self._guard(session.discard))
            self.rerecord_btn.on_click(lambda _: self._guard(session.rerecord))
            self.saved_md = gui.add_markdown("no episodes saved yet")
            self.replay_dd = gui.add_dropdown("Episode", ["(none)"], initial_value="(none)")
            self.replay_btn = gui.add_button("Replay", icon="player-play")
            self.replay_btn.on_click(lambda _: self._toggle_replay())
            # The picked episode's curation: to trash/ (nothing deleted), or its outcome
            # corrected. The operator's only, like motion: a watcher cannot curate.
            self.relabel_dd = gui.add_dropdown("Relabel as", ["success", "failure"],
                                               initial_value="success")
            self.relabel_btn = gui.add_button("Relabel", icon="tag")
            self.trash_btn = gui.add_button("Move to trash", icon="trash-x")
            self.relabel_btn.on_click(gated(lambda: self._guard(lambda: session.relabel(
                self.replay_dd.value, self.relabel_dd.value))))
            self.trash_btn.on_click(gated(lambda: self._guard(
                lambda: session.trash(self.replay_dd.value))))
        self.player: EpisodePlayer | None = None
        self.jobs_panel = JobsPanel(self.server, p.jobs, p.out, twin.task.name)
        self.policy_panel = PolicyPanel(self.server, p.runner, p.jobs, p.out, session.notify,
                                        gated)

    def _wrist_deg(self) -> float:
        """The commanded wrist yaw [deg], to the slider's step."""
        loop = self.parts.loop
        return float(round(np.degrees(wrist_yaw(loop.commanded.quat,
                                                self.parts.robot.spec.tool_down))))

    def _on_wrist(self) -> None:
        loop = self.parts.loop
        if not loop.wrist_yaw:
            self._note(f"{self.parts.robot.twin.task.name} holds the wrist top-down")
            self._revert(self.wrist, 0.0)
            return
        loop.turn(np.radians(float(self.wrist.value)) - np.radians(self._wrist_deg()))

    def _on_gizmo(self, event: viser.TransformControlsEvent) -> None:
        # While dragging, the gizmo is the operator's; otherwise it follows the target
        # (which also puts a watcher's drag back where it was).
        if not self.control.allows(event):
            self._dragging = False
            return
        self._dragging = event.phase != "end"
        self.parts.loop.set_gizmo_target(np.array(self.gizmo.position))

    def _gated(self, action: Callable[[], object],
               refused: Callable[[], object] | None = None) -> Callable[[Any], None]:
        """control.gated, ignoring the update events our own reverts raise."""
        inner = self.control.gated(action, refused)

        def callback(event: Any) -> None:
            if not self._reverting:
                inner(event)
        return callback

    def _revert(self, handle: Any, value: object) -> None:
        """A watcher changed a shared input: put it back (viser shares GUI state)."""
        self._reverting = True
        try:
            handle.value = value
        finally:
            self._reverting = False

    def _revert_task(self) -> None:
        twin = self.parts.robot.twin
        self._revert(self.task_dd, twin.task.name)
        self._revert(self.target_dd, twin.target)

    def _note(self, text: str) -> None:
        self.parts.session.notify(text)

    def _guard(self, action: "callable[[], object]") -> None:  # type: ignore[valid-type]
        try:
            action()
        except RoboGraspError as exc:
            self._note(f"error: {exc}")

    def _toggle_replay(self) -> None:
        if self.player is not None and self.player.playing:
            self.player.stop()
            return
        saved = {p.name: p for p in self.parts.session.saved}
        path = saved.get(self.replay_dd.value)
        if path is None:
            self._note("pick a saved episode to replay")
            return
        self.player = EpisodePlayer(path, self.parts.robot.twin, self._show_replay)
        self.player.start()
        self._note(f"replaying {path.name}")

    def _show_replay(self, images: dict[str, np.ndarray], data: object, t: int, n: int) -> None:
        for camera, handle in self.images.items():
            if camera in images:
                handle.image = images[camera]
        if data is not None:
            self.view.update(data)  # type: ignore[arg-type]
        self.replay_btn.label = f"Stop replay ({t + 1}/{n})"
        if t + 1 == n:
            self.replay_btn.label = "Replay"

    @property
    def replaying(self) -> bool:
        return self.player is not None and self.player.playing

    def _on_task(self) -> None:
        task = TASKS[self.task_dd.value]
        self.target_dd.options = list(task.target_names)
        self.target_dd.value = task.target_names[0]
        self._guard(lambda: self.parts.session.reset_scene(task.name, task.target_names[0]))

    # --- updates ------------------------------------------------------------------------
    def _run(self) -> None:
        rate = FixedRate(SCENE_HZ)
        status_every = max(1, int(SCENE_HZ / STATUS_HZ))
        feed_every = max(1, round(SCENE_HZ / FEED_HZ))
        i = 0
        while self._running.is_set():
            try:
                if not self.replaying:
                    if i % scene_every(len(self.server.get_clients())) == 0:
                        self._update_scene()
                    if i % feed_every == 0:
                        self._update_images()
                if i % status_every == 0:
                    self._update_status()
            except Exception as exc:  # noqa: BLE001 - a display glitch must not kill the UI
                self._note(f"dashboard: {exc}")
            i += 1
            rate.sleep()

    def _update_scene(self) -> None:
        robot = self.parts.robot
        with robot.lock:
            rebuilt = robot.twin is not self._twin
            if not rebuilt:
                poses = self.view.read(self._twin.data)
        if rebuilt:  # task or target changed: new model (meshes built outside the lock)
            self._twin = robot.twin
            self.view.remove()
            self.view = TwinSceneView(self.server, self._twin.model)
        else:
            self.view.send(poses)
        if not self._dragging:
            target = self.parts.loop.commanded.pos
            if np.linalg.norm(np.array(self.gizmo.position) - target) > 1e-4:
                self.gizmo.position = tuple(float(v) for v in target)
        self.scene_updates += 1

    def _update_images(self) -> None:
        snapshot = self.parts.rig.latest()
        if snapshot is None or snapshot.timestamp == self._last_snapshot_time:
            return
        self._last_snapshot_time = snapshot.timestamp
        task = self.parts.robot.twin.task
        names = task.class_names
        oriented = "yaw" in task.action_layout  # the box's turn says how to turn the wrist
        live = self.parts.live.latest() if self.parts.live is not None else None
        for camera, handle in self.images.items():
            image = snapshot.images.get(camera)
            if image is None:
                continue
            if camera == "front":  # what the headset's panel shows too (overlay.py)
                image = draw_detections(image, snapshot, live, names, oriented)
                image = self.prompt_view.show(
                    image, live.boxes if live is not None else snapshot.object_boxes)
                image = self.policy_panel.overlay(image)
            handle.image = image

    def _update_status(self) -> None:
        self.control.update()
        s = self.parts.status()
        clutch = "ENGAGED" if s["engaged"] else "released"
        self.status_md.content = (
            f"**Clutch** {clutch} · source `{s['source']}` · safety `{s['safety_state']}`  \n"
            f"**Operator** {s['control']['operator'] or 'nobody'} · watching "
            f"{max(0, s['control']['clients'] - (1 if s['control']['operator'] else 0))} · "
            f"ignored {s['control']['ignored_inputs']} inputs  \n"
            f"**Pose stream** {s['pose_hz']:.0f} Hz · headsets {s['xr_clients']} · "
            f"rejected {s['rejected_messages']} msgs, {s['rejected_jumps']} jumps  \n"
            f"**Loop** {s['loop_hz']:.0f} Hz "
            f"({'real-time' if s['loop_scheduling'].startswith('SCHED') else 'normal'}) · "
            f"IK error {s['ik_error_mm']:.2f} mm · "
            f"latency p50 {s['latency_ms_p50']:.2f} ms  \n"
            f"**EE** ({', '.join(f'{v:.3f}' for v in s['ee_pos'])}) m · gripper "
            f"{s['gripper']:.2f}  \n"
            + (f"**Detector** {s['detector_hz']:.1f} Hz" if s["detector_hz"] is not None
               else "**Boxes** ground truth (no --detector)")
            + _nodes_markdown(s["arm_connected"], s["nodes"]))
        self.wrist.disabled = not self.parts.loop.wrist_yaw
        if s["source"] != "gizmo" and abs(self.wrist.value - self._wrist_deg()) >= 1:
            # The headset, a policy or a scene reset turned the wrist: the slider follows
            # (a dashboard or keyboard turn in progress drives as "gizmo": left alone).
            self._revert(self.wrist, self._wrist_deg())
        self.start_btn.disabled = s["recording"]
        for button in (self.stop_btn, self.discard_btn):
            button.disabled = not s["recording"]
        state = "● REC" if s["recording"] else s["recorder_state"]  # or "writer stalled"
        self.rec_md.content = (
            f"**{state}** {s['episode_seconds']:.1f} s · {s['frames']} frames · "
            f"{s['dropped_frames']} dropped  \n{s['message']}")
        saved = self.parts.session.saved[-8:]
        names = [p.name for p in reversed(self.parts.session.saved)] or ["(none)"]
        if list(self.replay_dd.options) != names:  # a new save or a trashed one: newest
            self.replay_dd.options = names
            self.replay_dd.value = names[0]
        self.saved_md.content = (
            f"**Saved ({s['episodes_saved']})**  \n" + "  \n".join(
                f"`{p.name}`" for p in reversed(saved)) if saved else "no episodes saved yet")

    def stop(self) -> None:
        if self.player is not None:
            self.player.stop()
        self.jobs_panel.stop()
        self.policy_panel.stop()
        self._running.clear()
        self._thread.join(timeout=2.0)
        self.server.stop()


def _nodes_markdown(arm_connected: bool, nodes: dict[str, dict[str, object]]) -> str:
    """One line per bus node: liveliness and rate; an absent arm says teleop is off."""
    if not nodes:
        return ""
    lines = []
    for name, n in nodes.items():
        if n["ready"]:
            state = f"live · {n['hz']:.0f} Hz"
        elif n["alive"]:
            state = f"**STALE** (last {n['age_ms']} ms ago)"
        else:
            state = "**MISSING**"
        if n.get("bad_frames"):  # cameras: frames refused and dropped
            state += f" · {n['bad_frames']} bad frames"
        lines.append(f"`{name}` {state}")
    head = "" if arm_connected else "  \n**Arm not connected: teleop disabled**"
    return head + "  \n**Bus** " + " · ".join(lines)
