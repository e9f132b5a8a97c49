"""The operator's episodes: one object owns recording on the app's robot.

Start, Stop + Save (with its outcome), Discard, Re-record, the scene reset between
episodes, trash / relabel of a saved episode, the prompt box stored with the next episode of a prompted task, and the one
status line the dashboard shows (`message`). The dashboard, the policy runner, the headset
buttons and the keyboard page all act through this object; none of them sees the app,
which only builds it and feeds it camera snapshots (teleop_app/app.py).

Locking: one re-entrant lock serialises the recording actions and the scene reset (a
reset while recording is refused). It is never held while waiting on the writer process,
so a stalled writer cannot hang the dashboard or the headset (docs/reliability.md).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import numpy as np

from robograsp.actions import Action, wrist_yaw
from robograsp.data.curate import Selection, relabel, remove
from robograsp.data.meta import CameraInfo, EpisodeMeta
from robograsp.errors import RoboGraspError
from robograsp.geometry import Pose
from robograsp.prompt import PromptBox
from robograsp.sim.observe import Observation
from robograsp.sim.twin import Twin
from robograsp.tasks.metrics import GraspMonitor, SuccessMonitor
from teleop_app.devices.rig import CameraRig
from teleop_app.perception.live_detector import LiveDetector
from teleop_app.recording.recorder import Episode, Recorder

OUTCOMES = ("auto", "success", "failure")
# [s] stop_and_save() waits this long for the save, outside the lock (0 for the event
# loop and dashboard callbacks: the result then arrives in `message`).
SAVE_WAIT_S = 10.0


class SceneRobot(Protocol):
    """What recording needs of the robot: its twin (the scene, the success check) under
    its lock, and a scene reset between episodes."""

    lock: threading.RLock

    @property
    def twin(self) -> Twin: ...

    def reset_scene(self, task: str | None = None, target: str | None = None) -> None: ...


class CommandSource(Protocol):
    """What recording needs of the control loop: the commanded action, recorded each
    step, and a resync after the scene reset moves the arm home (told first whether the
    new task's actions carry the wrist yaw)."""

    @property
    def commanded(self) -> Pose: ...

    @property
    def gripper(self) -> float: ...

    def set_wrist_yaw(self, enabled: bool) -> None: ...

    def resync(self) -> None: ...


class RecordingSession:
    def __init__(self, out: Path, robot: SceneRobot, loop: CommandSource, rig: CameraRig,
                 live: LiveDetector | None, seed: int, message: str = "") -> None:
        self.robot, self.loop, self.rig, self.live = robot, loop, rig, live
        self.seed = seed
        self.message = message  # the operator's status line (dashboard, /api/status)
        self.prompt: PromptBox | None = None  # the operator's prompt box (dashboard)
        self.recorder = Recorder(out, action=self._action,
                                 prediction=live.best_boxes if live is not None else None,
                                 oriented_predictions=live is not None and live.oriented,
                                 on_error=self._on_recording_error,
                                 on_stall=self._on_writer_stall)
        self._monitors: tuple[SuccessMonitor, GraspMonitor] | None = None
        self._lock = threading.RLock()

    # --- what the rest of the app reads -------------------------------------------------
    @property
    def recording(self) -> bool:
        return self.recorder.recording

    @property
    def saved(self) -> list[Path]:
        return self.recorder.saved

    def notify(self, text: str) -> None:
        """Put `text` on the operator's status line."""
        self.message = text

    # --- camera snapshots (rig listeners) -----------------------------------------------
    def on_snapshot(self, snapshot: Observation) -> None:
        """Score the episode on the twin (auto outcome, grasp counts); the recorder takes
        the frames through its own listener."""
        monitors = self._monitors
        if monitors is None:
            return
        with self.robot.lock:
            monitors[0].update()
            monitors[1].update(self.loop.gripper)

    # --- the operator's actions ---------------------------------------------------------
    def set_prompt(self, prompt: PromptBox | None) -> None:
        """The operator's prompt box: shown on the feed, stored with the next episode of a
        prompted task (instead of the twin's box of the target)."""
        self.prompt = prompt

    def start_recording(self, source: str = "teleop",
                        human: Callable[[], bool] | None = None) -> None:
        """source: "teleop", or "policy" for a policy run, whose `human` says per step
        whether the operator has taken over (recorded as /action_human). Returns at once:
        the file is opened on the recorder's thread (a failure arrives in `message`)."""
        with self._lock:
            twin = self.robot.twin
            task = twin.task
            prompt = tuple(float(v) for v in twin.grasp_box(twin.target)) if task.prompted else None
            if task.prompted and self.prompt is not None:
                prompt = self.prompt.grasp_box()
            meta = EpisodeMeta(
                task=task.name, target=twin.target, robot=twin.robot.name, source=source,
                fps=self.rig.fps, class_names=task.class_names, action_layout=task.action_layout,
                joint_names=twin.robot.arm_joints, object_names=twin.objects,
                prompt_box=prompt, seed=self.seed,
            )
            cameras = {c: CameraInfo(c, *self.rig.image_size(c), self.rig.intrinsics(c))
                       for c in self.rig.camera_names}
            with self.robot.lock:
                self._monitors = (SuccessMonitor(twin, twin.target),
                                  GraspMonitor(twin, twin.target))
            if self.live is not None:
                self.live.prompt_class = twin.target if task.prompted else None
            self.recorder.start(meta, cameras, human=human)
            self.message = "recording"

    def stop_and_save(self, outcome: str = "auto", wait: float = SAVE_WAIT_S) -> Path | None:
        """Stop the episode and hand its save to the recorder's thread; the scene resets
        at once (the frames are already captured). Waits up to `wait` s for the file,
        outside the lock and not at all once the writer is stalled; returns it, or None
        when nothing was saved (yet): `message` then says what happened, now or later."""
        if outcome not in OUTCOMES:
            raise RoboGraspError(f"outcome {outcome!r} unknown; choose from "
                                 f"{', '.join(OUTCOMES)}")
        with self._lock:
            episode = self.recorder.stop()
            success, extra = self._take_outcome(outcome)
            if episode is None:
                self.message = self.recorder.error or "nothing to save"
                return None
            note = ""
            if episode.accepted:  # an empty episode is discarded: nothing to reset
                try:
                    self.reset_scene()
                except RoboGraspError as exc:  # e.g. the loop process is gone: still saved
                    note = f"; scene not reset: {exc}"
            self.message = "saving…"
            self.recorder.save(episode, success, extra, self._saved_message(success, note))
        return self.recorder.wait(episode, wait) if wait > 0 else None

    def discard(self) -> None:
        with self._lock:
            self._monitors = None
            if self.recorder.recording:
                self.recorder.discard()
                self.message = "episode discarded"
                self.reset_scene()

    def rerecord(self) -> None:
        self.discard()
        self.start_recording()

    def toggle_recording(self) -> None:
        """Keys and headset buttons (on the event loop): never waits on the writer."""
        try:
            if self.recorder.recording:
                self.stop_and_save(wait=0.0)
            else:
                self.start_recording()
        except RoboGraspError as exc:
            self.message = f"error: {exc}"

    def reset_scene(self, task: str | None = None, target: str | None = None) -> None:
        with self._lock:
            if self.recorder.recording:
                raise RoboGraspError("stop or discard the episode before resetting the scene")
            self.robot.reset_scene(task, target)
            self.loop.set_wrist_yaw("yaw" in self.robot.twin.task.action_layout)
            self.loop.resync()

    # --- curation of this session's saved episodes (robograsp/data/curate.py) ----------
    def _saved_path(self, name: str) -> Path:
        for path in self.recorder.saved:
            if path.name == name:
                return path
        raise RoboGraspError(f"{name!r} is not an episode saved in this session")

    def trash(self, name: str) -> Path:
        """Move a saved episode to `<out>/trash/` (kept there, out of training and export);
        `robograsp dataset mv <out>/trash <out> --file NAME` restores it."""
        path = self._saved_path(name)
        result = remove(path.parent, Selection(files=(str(path),)))
        (_, where), = result.moved
        self.recorder.saved.remove(path)
        self.message = f"moved {name} to {where.parent.name}/ (restore: robograsp dataset mv)"
        return where

    def relabel(self, name: str, outcome: str) -> None:
        """Set a saved episode's outcome (atomic rewrite of the file)."""
        changed = relabel(self._saved_path(name), outcome)
        self.message = (f"relabelled {name} {outcome}" if changed
                        else f"{name} is already a {outcome}")

    def close(self) -> None:
        """An unsaved episode is discarded, the writer process ends."""
        self.recorder.close()

    # --- internals ----------------------------------------------------------------------
    def _action(self) -> np.ndarray:
        """The commanded action, in the task's layout (the wrist yaw where it has one)."""
        layout = self.robot.twin.task.action_layout
        commanded = self.loop.commanded
        yaw = wrist_yaw(commanded.quat, self.robot.spec.tool_down) if "yaw" in layout else 0.0
        return Action(commanded.pos, self.loop.gripper, yaw).vector(layout)

    def _on_recording_error(self, message: str) -> None:
        self._monitors = None
        self.message = f"error: {message}"

    def _on_writer_stall(self, message: str) -> None:
        """Recorder thread: the writer stopped answering. The episode ends now with its
        outcome so far; it is saved if the writer resumes (quarantined if it is killed).
        The scene is left as it is: the operator sees why in `message`."""
        with self._lock:  # never held while waiting on the writer, so this cannot deadlock
            episode = self.recorder.stop()
            success, extra = self._take_outcome("auto")
            if episode is not None:
                self.recorder.save(episode, success, extra, self._saved_message(success, ""))
            self.message = f"error: {message}"

    def _take_outcome(self, outcome: str) -> tuple[bool, dict[str, int]]:
        """End the episode's monitors: (success, grasp counts for the file's attrs)."""
        monitors, self._monitors = self._monitors, None
        attempts = grasps = 0
        auto_success = False
        if monitors is not None:
            monitors[1].close()
            auto_success = monitors[0].success
            attempts, grasps = monitors[1].attempts, monitors[1].successes
        success = auto_success if outcome == "auto" else outcome == "success"
        return success, {"grasp_attempts": attempts, "grasp_successes": grasps}

    def _saved_message(self, success: bool, note: str) -> Callable[[Episode], None]:
        def done(episode: Episode) -> None:  # on the recorder thread, when the save ends
            if episode.result is None:
                self.message = self.recorder.error or "nothing to save"
                return
            early = (f"; stopped early: {episode.stop_reason}"
                     if episode.stop_reason is not None else "")
            outcome = "success" if success else "failure"
            self.message = f"saved {episode.result.name} ({outcome}){early}{note}"
        return done
