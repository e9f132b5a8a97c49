"""Episode recording off the control path.

Snapshots arrive on the camera rig's thread and go into a bounded queue; a writer thread
hands them to robograsp's EpisodeWriter, which by default runs in its own process
(robograsp/data/writer_process.py) and JPEG-encodes and appends them there. Neither the
control loop nor the rig ever waits on disk: if the writer falls behind, snapshots are
dropped and counted, and the count is shown on the dashboard and stored with the episode.

A write that fails (a full disk, a file-size limit, an I/O error, a writer process that
crashed) stops the episode at once: its partial file is deleted (freeing the space), `error`
says why, `on_error` is called, and the app goes on running; episodes saved before are never
touched.
"""

from __future__ import annotations

import contextlib
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robograsp.data.meta import CameraInfo, EpisodeMeta
from robograsp.data.writer import EpisodeWriter
from robograsp.data.writer_process import (
    RemoteEpisodeWriter,
    WriterProcess,
    WriterProcessError,
)
from robograsp.errors import RoboGraspError
from robograsp.sim.observe import Observation

ActionProvider = Callable[[], np.ndarray]
PredictionProvider = Callable[[], np.ndarray]
ErrorHandler = Callable[[str], None]
HumanMark = Callable[[], bool]  # policy runs: has the operator taken over right now?
# What closing a file on a full disk can raise (h5py turns some HDF5 failures into
# RuntimeError); the partial file is unlinked regardless.
_CLEANUP_ERRORS = (OSError, RuntimeError, RoboGraspError)


Writer = EpisodeWriter | RemoteEpisodeWriter


def _drop(writer: Writer) -> None:
    """Discard an episode whose writes failed, without letting HDF5 hit the full disk again.

    Closing an HDF5 file flushes its metadata; on a disk that is still full that flush fails
    too, and HDF5 2.0 can then crash the whole process (seen: a segfault in H5Fclose after
    ENOSPC). Truncating the partial file first gives its space back, so the close succeeds;
    the file is deleted right after anyway.
    """
    with contextlib.suppress(OSError):
        os.truncate(writer.path, 0)
    with contextlib.suppress(*_CLEANUP_ERRORS):
        writer.discard()


def describe(exc: BaseException) -> str:
    """A short reason: 'No space left on device (errno 28)' rather than HDF5's trace."""
    if isinstance(exc, WriterProcessError):
        return str(exc.strerror)
    if isinstance(exc, OSError) and exc.errno:
        return f"{os.strerror(exc.errno)} (errno {exc.errno})"
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
QUEUE_STEPS = 64


@dataclass(frozen=True)
class RecorderStatus:
    recording: bool
    frames: int
    dropped: int
    seconds: float
    last_saved: Path | None
    error: str | None


class Recorder:
    """Start / stop+save / discard episodes; feed it with `on_snapshot`."""

    def __init__(self, out_dir: Path, action: ActionProvider,
                 prediction: PredictionProvider | None = None,
                 on_error: ErrorHandler | None = None, isolated: bool = True) -> None:
        """action: the commanded action now; prediction: the live detector's best box now
        (recorded as /observations/grasp_box_pred when given); on_error: called (on the
        writer thread) with the message when a write fails and the episode is stopped;
        isolated: write in a child process (see module doc) rather than in this one."""
        self.out_dir = out_dir
        self._process = WriterProcess() if isolated else None
        if self._process is not None:
            self._process.start()
        self._action = action
        self._prediction = prediction
        self._on_error = on_error
        self._failed = threading.Event()  # the writer thread gave up on this episode
        self._queue: queue.Queue[
            tuple[Observation, np.ndarray, np.ndarray | None, bool | None] | None] = (
            queue.Queue(QUEUE_STEPS))
        self._human: HumanMark | None = None
        self._writer: Writer | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._frames = 0
        self._dropped = 0
        self._started = 0.0
        self._first_stamp: float | None = None
        self.last_saved: Path | None = None
        self.saved: list[Path] = []
        self.error: str | None = None

    @property
    def recording(self) -> bool:
        return self._writer is not None and not self._failed.is_set()

    def start(self, meta: EpisodeMeta, cameras: dict[str, CameraInfo],
              human: HumanMark | None = None) -> Path:
        """human: for policy runs, whether the operator has taken over, read with every
        step (recorded as /action_human when given)."""
        with self._lock:
            if self._writer is not None and not self._failed.is_set():
                raise RoboGraspError("already recording; stop or discard first")
            self._finish()  # a failed episode's writer thread has ended; collect it
            self.error = None
            try:
                opener = self._process.open if self._process is not None else EpisodeWriter
                writer = opener(self.out_dir, meta, cameras,
                                predictions=self._prediction is not None,
                                human_marks=human is not None)
            except OSError as exc:  # e.g. the disk is full before the first frame
                self.error = f"cannot start recording in {self.out_dir}: {describe(exc)}"
                raise RoboGraspError(self.error) from exc
            self._failed.clear()
            self._human = human
            self._writer = writer
            self._frames = self._dropped = 0
            self._first_stamp = None
            self._started = time.monotonic()
            self._thread = threading.Thread(target=self._drain, args=(self._writer,),
                                            name="recorder", daemon=True)
            self._thread.start()
            return self._writer.path

    def on_snapshot(self, snapshot: Observation) -> None:
        """Rig-thread callback: enqueue one step, never block."""
        if self._writer is None or self._failed.is_set():
            return
        try:
            prediction = self._prediction() if self._prediction is not None else None
            human = self._human() if self._human is not None else None
            self._queue.put_nowait((snapshot, self._action(), prediction, human))
        except queue.Full:
            self._dropped += 1

    def _drain(self, writer: Writer) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            snapshot, action, prediction, human = item
            if self._first_stamp is None:
                self._first_stamp = snapshot.timestamp
            step = snapshot.as_step()
            step["timestamp"] = max(0.0, snapshot.timestamp - self._first_stamp)
            try:
                writer.add_step(**step, action=action, grasp_box_pred=prediction, human=human)
                self._frames += 1
            except (RoboGraspError, OSError) as exc:
                self._fail(writer, f"recording stopped, episode not saved: {describe(exc)}")
                return

    def _fail(self, writer: Writer, message: str) -> None:
        """Writer thread: stop this episode and free its disk space; the app goes on."""
        self.error = message
        self._failed.set()
        _drop(writer)
        if self._on_error is not None:
            self._on_error(message)

    def _finish(self) -> Writer | None:
        writer, self._writer = self._writer, None
        if writer is not None and self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=30.0)
            self._thread = None
        while True:  # a writer thread that gave up early leaves its backlog behind
            try:
                self._queue.get_nowait()
            except queue.Empty:
                break
        return writer

    def stop_and_save(self, success: bool, extra: dict[str, int] | None = None) -> Path | None:
        """Finish the episode; returns the saved file, or None when nothing was recorded."""
        with self._lock:
            writer = self._finish()
            if writer is None:
                return None
            if self._frames == 0 or self.error is not None or self._failed.is_set():
                with contextlib.suppress(*_CLEANUP_ERRORS):
                    writer.discard()
                if self.error is None:
                    self.error = "nothing recorded: episode discarded"
                return None
            attrs = {"dropped_frames": self._dropped, **(extra or {})}
            try:
                path = writer.save(success, attrs)
            except OSError as exc:  # e.g. the disk filled up while closing the file
                _drop(writer)
                self.error = f"saving failed, episode not saved: {describe(exc)}"
                return None
            except RoboGraspError as exc:  # closed and complete but not published
                self.error = f"saving failed: {exc}"
                return None
            self.last_saved = path
            self.saved.append(path)
            return path

    def discard(self) -> None:
        with self._lock:
            writer = self._finish()
            if writer is not None:
                with contextlib.suppress(*_CLEANUP_ERRORS):
                    writer.discard()

    def close(self) -> None:
        """Discard an episode still open and end the writer process (app shutdown)."""
        self.discard()
        if self._process is not None:
            self._process.close()

    def status(self) -> RecorderStatus:
        return RecorderStatus(
            recording=self.recording, frames=self._frames, dropped=self._dropped,
            seconds=time.monotonic() - self._started if self.recording else 0.0,
            last_saved=self.last_saved, error=self.error,
        )
