"""Episode recording off the control path, and off every caller's thread.

Snapshots arrive on the camera rig's thread and join a bounded queue; the recorder's own
thread hands them to robograsp's EpisodeWriter, which by default runs in its own process
(robograsp/data/writer_process.py) and JPEG-encodes and appends them there. Neither the
control loop nor the rig ever waits on disk: if the writer falls behind, snapshots are
dropped and counted, and the count is shown on the dashboard and stored with the episode.

Start, stop+save, discard and close never wait on the writer either: they queue a request
for the recorder's thread, in order with the snapshots, and return at once (the app calls
them under its lock, from the aiohttp event loop and from dashboard callbacks). A save's
result arrives later, in the episode (`wait` with a bound) and its `on_done` callback.

A write that fails (a full disk, a file-size limit, an I/O error) stops the episode at
once: its partial file is deleted (freeing the space), `error` says why, `on_error` is
called, and the app goes on running; episodes saved before are never touched. A writer
process that dies, hangs or is killed costs the episode its end, not its frames: the
partial file goes to `<out>/quarantine/` with a note (recovery.py), never deleted.

A writer that stops running (no heartbeat for STALL_S during a request) is *stalled*:
`status()` says so, the episode stops taking frames (`on_stall`: the app ends it with its
outcome), and the request goes on waiting. If the writer resumes, the frames already
queued are written and the episode is saved, marked `stopped_early`; if it is killed (by
anyone, by `close()` after a bounded wait, or after STALL_KILL_S), its partial is
quarantined.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robograsp.data.meta import CameraInfo, EpisodeMeta
from robograsp.data.schema import NO_OBB
from robograsp.data.writer import EpisodeWriter
from robograsp.data.writer_process import (
    STALL_S,
    RemoteEpisodeWriter,
    WriterProcess,
    WriterProcessError,
)
from robograsp.errors import RoboGraspError
from robograsp.sim.observe import Observation
from teleop_app.recording.episode import (
    CLEANUP_ERRORS,
    Episode,
    HumanMark,
    describe,
    drop,
    quarantine,
)

ActionProvider = Callable[[], np.ndarray]
# The live detector's best box now (6,), and the rotated box it is drawn around (7,) or
# None from an axis-aligned detector: read together, so the two belong to one frame.
PredictionProvider = Callable[[], tuple[np.ndarray, np.ndarray | None]]
ErrorHandler = Callable[[str], None]
DoneHandler = Callable[[Episode], None]
QUEUE_STEPS = 64
CLOSE_WAIT_S = 5.0  # [s] close(): queued saves may finish this long before the writer is killed
STALLED_GRACE_S = 1.0  # [s] close(): a writer already stalled gets only this long
STALL_REASON = "the episode writer stalled"
_SLICE_S = 0.05  # [s] how often a bounded wait looks at the writer

__all__ = ["QUEUE_STEPS", "Episode", "Recorder", "RecorderStatus", "describe"]


@dataclass(frozen=True)
class RecorderStatus:
    """state: "recording", "saving" (requests still queued), "writer stalled" or "idle"."""

    recording: bool
    frames: int
    dropped: int
    seconds: float
    saved: int  # episodes saved this session (less any moved to the trash)
    last_saved: Path | None
    error: str | None
    state: str
    writer_stalled: bool


class Recorder:
    """Start / stop+save / discard episodes; feed it with `on_snapshot`."""

    def __init__(self, out_dir: Path, action: ActionProvider,
                 prediction: PredictionProvider | None = None,
                 on_error: ErrorHandler | None = None, isolated: bool = True,
                 on_stall: ErrorHandler | None = None,
                 oriented_predictions: bool = False) -> None:
        """action: the commanded action now; prediction: the live detector's best boxes
        now (recorded as /observations/grasp_box_pred when given; with
        oriented_predictions, an oriented detector's rotated one as grasp_obb_pred);
        on_error: called (on the recorder thread) with the message when a write fails
        and the episode is stopped;
        on_stall: called (on the recorder thread) when the writer stalls, to end the
        episode (`stop` + `save`; without it the episode is saved as a failure);
        isolated: write in a child process (see module doc) rather than in this one (no
        stall detection then)."""
        self.out_dir = out_dir
        self._process = WriterProcess(on_stall=self._stalled) if isolated else None
        if self._process is not None:
            self._process.start()
        self._action = action
        self._prediction = prediction
        self._obb_predictions = prediction is not None and oriented_predictions
        self._on_error = on_error
        self._on_stall = on_stall
        self._cond = threading.Condition()  # guards the inbox and _current; held briefly
        self._inbox: deque[tuple[Any, ...]] = deque()
        self._queued_steps = 0
        self._busy = False  # the recorder thread is working on a request
        self._current: Episode | None = None  # the episode taking frames
        self._shown: Episode | None = None  # the latest one started (for status)
        self._stall_message: str | None = None
        self._closed = False
        self._aborted = False  # close() killed the writer: nothing new is opened
        self.last_saved: Path | None = None
        # last_saved and `saved` change, and are read, together under it: read apart, a
        # status taken mid-save showed the new count beside the previous file.
        self._saved_lock = threading.Lock()
        self.saved: list[Path] = []
        self.quarantined: list[Path] = []
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    # --- any thread, never waits on the writer -------------------------------------------
    @property
    def recording(self) -> bool:
        """Taking frames: an episode is open and its writer is not stalled (the stall
        handler ends it a moment after the watchdog fires)."""
        return self._current is not None and not self.writer_stalled

    @property
    def writer_stalled(self) -> bool:
        return self._process is not None and self._process.stalled_for >= STALL_S

    @property
    def writer_pid(self) -> int | None:
        return self._process.pid if self._process is not None else None

    def _post(self, item: tuple[Any, ...]) -> None:
        with self._cond:
            self._inbox.append(item)
            self._cond.notify()

    def start(self, meta: EpisodeMeta, cameras: Mapping[str, CameraInfo],
              human: HumanMark | None = None) -> Episode:
        """Begin an episode now (its file is opened on the recorder thread; a failure
        there arrives through `error` and `on_error`). human: for policy runs, whether
        the operator has taken over, read with every step (recorded as /action_human)."""
        with self._cond:
            if self._closed:
                raise RoboGraspError("the recorder is closed")
            if self.writer_stalled:
                raise RoboGraspError(
                    f"cannot start recording: {STALL_REASON} and has not answered for "
                    f"{self._stalled_for():.0f} s (the last episode is saved if it resumes)")
            if self._current is not None:
                raise RoboGraspError("already recording; stop or discard first")
            self.error = None
            episode = Episode(meta, dict(cameras), human)
            self._current = self._shown = episode
            self._post(("open", episode))
            return episode

    def _stalled_for(self) -> float:
        return self._process.stalled_for if self._process is not None else 0.0

    def on_snapshot(self, snapshot: Observation) -> None:
        """Rig-thread callback: enqueue one step, never block."""
        episode = self._current
        if episode is None:
            return
        prediction = self._prediction() if self._prediction is not None else None
        human = episode.human() if episode.human is not None else None
        item = ("step", episode, (snapshot, self._action(), prediction, human))
        with self._cond:
            if self._current is not episode:
                return
            if self._queued_steps >= QUEUE_STEPS:
                episode.dropped += 1
                return
            self._queued_steps += 1
            episode.accepted += 1
            self._inbox.append(item)
            self._cond.notify()

    def stop(self) -> Episode | None:
        """Stop taking frames; returns the episode, to `save` (or None if none records)."""
        with self._cond:
            episode, self._current = self._current, None
            return episode

    def save(self, episode: Episode, success: bool, extra: Mapping[str, Any] | None = None,
             on_done: DoneHandler | None = None) -> None:
        """Queue the save of a stopped episode; `on_done(episode)` runs on the recorder
        thread once it is saved (`episode.result`) or given up (`error` says why)."""
        episode.on_done = on_done
        self._post(("save", episode, success, dict(extra or {})))

    def stop_and_save(self, success: bool, extra: Mapping[str, Any] | None = None,
                      on_done: DoneHandler | None = None) -> Episode | None:
        episode = self.stop()
        if episode is not None:
            self.save(episode, success, extra, on_done)
        return episode

    def discard(self) -> None:
        episode = self.stop()
        if episode is not None:
            self._post(("discard", episode))

    def wait(self, episode: Episode, timeout: float) -> Path | None:
        """The saved file, waiting at most `timeout` s and not at all once the writer is
        stalled (the result then comes later). Never call it under a lock others need."""
        deadline = time.monotonic() + timeout
        while not episode.done.wait(_SLICE_S):
            if time.monotonic() > deadline or self.writer_stalled:
                return None
        return episode.result

    def close(self, timeout: float = CLOSE_WAIT_S) -> None:
        """Discard an episode still recording, let queued saves finish for up to `timeout`
        s (STALLED_GRACE_S once the writer is stalled), then end the writer process; one
        still busy is killed and its partial quarantined. Returns within timeout + ~4 s."""
        with self._cond:
            episode, self._current, self._closed = self._current, None, True
        if episode is not None:
            self._post(("discard", episode, True))
        self._post(("close",))
        deadline = time.monotonic() + timeout
        stalled_at: float | None = None
        while self._thread.is_alive():
            self._thread.join(_SLICE_S)
            now = time.monotonic()
            if stalled_at is None and self.writer_stalled:
                stalled_at = now
            if now > deadline or (stalled_at is not None and now - stalled_at > STALLED_GRACE_S):
                break
        if self._thread.is_alive() and self._process is not None:
            self._aborted = True
            self._process.kill("the app is closing and the writer did not finish in time")
            self._thread.join(2.0)
        if self._process is not None:
            self._process.close(timeout=2.0)

    def status(self) -> RecorderStatus:
        with self._saved_lock:
            saved, last_saved = len(self.saved), self.last_saved
        episode = self._current or self._shown
        stalled = self.writer_stalled
        recording = self._current is not None and not stalled
        state = ("writer stalled" if stalled else "recording" if recording
                 else "saving" if self._busy or self._inbox else "idle")
        return RecorderStatus(
            recording=recording, frames=episode.frames if episode else 0,
            dropped=episode.dropped if episode else 0,
            seconds=time.monotonic() - episode.started if recording and episode else 0.0,
            saved=saved, last_saved=last_saved, error=self.error, state=state,
            writer_stalled=stalled)

    # --- the recorder thread --------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._inbox:
                    self._busy = False
                    self._cond.wait()
                item = self._inbox.popleft()
                self._busy = True
                if item[0] == "step":
                    self._queued_steps -= 1
            if item[0] == "close":
                self._busy = False
                return
            try:
                getattr(self, f"_do_{item[0]}")(*item[1:])
            except Exception as exc:  # noqa: BLE001 - this thread must outlive any bug, or
                self.error = f"recorder: {describe(exc)}"  # every later save would wait
            if self._stall_message is not None and not self.writer_stalled:
                if self.error == self._stall_message:  # it resumed; the save says the rest
                    self.error = None
                self._stall_message = None

    def _do_open(self, episode: Episode) -> None:
        if self._aborted:
            self._give_up(episode, "recording not started: the app is closing")
            return
        try:
            if self._process is not None:
                episode.writer = self._process.open(
                    self.out_dir, episode.meta, episode.cameras,
                    predictions=self._prediction is not None,
                    human_marks=episode.human is not None, obbs=True,
                    obb_predictions=self._obb_predictions)
            else:
                episode.writer = EpisodeWriter(
                    self.out_dir, episode.meta, episode.cameras,
                    predictions=self._prediction is not None,
                    human_marks=episode.human is not None, obbs=True,
                    obb_predictions=self._obb_predictions)
        except (OSError, RoboGraspError) as exc:  # e.g. the disk is full before the first frame
            self._give_up(episode, f"cannot start recording in {self.out_dir}: "
                                   f"{describe(exc)}")

    def _do_step(self, episode: Episode,
                 payload: tuple[Observation, np.ndarray,
                                tuple[np.ndarray, np.ndarray | None] | None, bool | None]
                 ) -> None:
        writer = episode.writer
        if writer is None or episode.failed:
            return
        snapshot, action, prediction, human = payload
        if episode.first_stamp is None:
            episode.first_stamp = snapshot.timestamp
        step = snapshot.as_step()
        step["timestamp"] = max(0.0, snapshot.timestamp - episode.first_stamp)
        box, obb = prediction if prediction is not None else (None, None)
        if self._obb_predictions:
            step["grasp_obb_pred"] = np.asarray(NO_OBB) if obb is None else obb
        try:
            writer.add_step(**step, action=action, grasp_box_pred=box, human=human)
            episode.frames += 1
        except WriterProcessError as exc:
            self._give_up(episode, f"recording stopped: {describe(exc)}; "
                                   f"{self._quarantine(episode, exc)}")
        except (RoboGraspError, OSError) as exc:
            drop(writer)
            self._give_up(episode, f"recording stopped, episode not saved: {describe(exc)}")

    def _do_save(self, episode: Episode, success: bool, extra: dict[str, Any]) -> None:
        try:
            writer = episode.writer
            if episode.failed or writer is None:
                return  # `error` says why already
            if episode.frames == 0:
                with contextlib.suppress(*CLEANUP_ERRORS):
                    writer.discard()
                self.error = self.error or "nothing recorded: episode discarded"
                return
            attrs = {"dropped_frames": episode.dropped, **extra}
            if episode.stop_reason is not None:
                attrs["stopped_early"] = episode.stop_reason
            try:
                path = writer.save(success, attrs)
            except WriterProcessError as exc:  # it may be complete: never deleted
                self.error = (f"saving failed: {describe(exc)}; "
                              f"{self._quarantine(episode, exc)}")
                return
            except OSError as exc:  # e.g. the disk filled up while closing the file
                drop(writer)
                self.error = f"saving failed, episode not saved: {describe(exc)}"
                return
            except RoboGraspError as exc:  # closed and complete but not published
                self.error = f"saving failed: {exc}"
                return
            with self._saved_lock:
                episode.result = self.last_saved = path
                self.saved.append(path)
        finally:
            self._finish(episode)

    def _do_discard(self, episode: Episode, keep_if_lost: bool = False) -> None:
        """keep_if_lost: the app is closing, nobody asked to delete these frames: if the
        writer is lost meanwhile its partial is quarantined instead."""
        writer = episode.writer
        try:
            if writer is not None and not episode.failed:
                try:
                    if isinstance(writer, RemoteEpisodeWriter):
                        writer.discard(keep_if_lost=keep_if_lost)
                    else:
                        writer.discard()
                except WriterProcessError as exc:  # lost, with keep_if_lost only
                    self.error = f"closing: {describe(exc)}; {self._quarantine(episode, exc)}"
                except CLEANUP_ERRORS:
                    pass
        finally:
            episode.failed = True
            self._finish(episode)

    def _finish(self, episode: Episode) -> None:
        try:
            if episode.on_done is not None:
                episode.on_done(episode)
        finally:
            episode.done.set()

    def _give_up(self, episode: Episode, message: str) -> None:
        """Recorder thread: this episode cannot be saved any more; the app goes on."""
        episode.failed = True
        with self._cond:
            if self._current is episode:
                self._current = None
        self.error = message
        if self._on_error is not None:
            self._on_error(message)

    def _quarantine(self, episode: Episode, exc: BaseException) -> str:
        """The partial file of a writer that died, hung or was killed goes aside (never
        deleted); returns what happened to it, for the message."""
        said, moved = quarantine(episode, Path(self.out_dir), describe(exc))
        if moved is not None:
            self.quarantined.append(moved)
        return said

    def _stalled(self, reason: str) -> None:
        """Recorder thread, inside a request the writer does not answer (WriterProcess's
        on_stall): the episode stops taking frames now; the request keeps waiting."""
        message = (f"{reason}: recording stopped; the frames written are saved if it "
                   "resumes, quarantined if it is killed")
        self.error = self._stall_message = message
        episode = self._current
        if episode is not None:
            episode.stop_reason = STALL_REASON
        try:
            if self._on_stall is not None:
                self._on_stall(message)  # the app ends the episode with its outcome
        except Exception as exc:  # noqa: BLE001 - a raise here would desync the writer pipe
            self.error = f"{message} (ending the episode failed: {describe(exc)})"
        left = self.stop()  # whatever the handler did not end
        if left is not None:
            self.save(left, False)
