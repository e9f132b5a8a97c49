"""Episode recording off the control path.

Snapshots arrive on the camera rig's thread and go into a bounded queue; a writer thread
JPEG-encodes and appends them through robograsp's EpisodeWriter. Neither the control loop
nor the rig ever waits on disk: if the writer falls behind, snapshots are dropped and
counted, and the count is shown on the dashboard and stored with the episode.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robograsp.data.meta import CameraInfo, EpisodeMeta
from robograsp.data.writer import EpisodeWriter
from robograsp.errors import RoboGraspError
from robograsp.sim.observe import Observation

ActionProvider = Callable[[], np.ndarray]
PredictionProvider = Callable[[], np.ndarray]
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
                 prediction: PredictionProvider | None = None) -> None:
        """action: the commanded action now; prediction: the live detector's best box now
        (recorded as /observations/grasp_box_pred when given)."""
        self.out_dir = out_dir
        self._action = action
        self._prediction = prediction
        self._queue: queue.Queue[tuple[Observation, np.ndarray, np.ndarray | None] | None] = (
            queue.Queue(QUEUE_STEPS))
        self._writer: EpisodeWriter | None = None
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
        return self._writer is not None

    def start(self, meta: EpisodeMeta, cameras: dict[str, CameraInfo]) -> Path:
        with self._lock:
            if self._writer is not None:
                raise RoboGraspError("already recording; stop or discard first")
            self.error = None
            self._writer = EpisodeWriter(self.out_dir, meta, cameras,
                                         predictions=self._prediction is not None)
            self._frames = self._dropped = 0
            self._first_stamp = None
            self._started = time.monotonic()
            self._thread = threading.Thread(target=self._drain, args=(self._writer,),
                                            name="recorder", daemon=True)
            self._thread.start()
            return self._writer.path

    def on_snapshot(self, snapshot: Observation) -> None:
        """Rig-thread callback: enqueue one step, never block."""
        if self._writer is None:
            return
        try:
            prediction = self._prediction() if self._prediction is not None else None
            self._queue.put_nowait((snapshot, self._action(), prediction))
        except queue.Full:
            self._dropped += 1

    def _drain(self, writer: EpisodeWriter) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            snapshot, action, prediction = item
            if self._first_stamp is None:
                self._first_stamp = snapshot.timestamp
            step = snapshot.as_step()
            step["timestamp"] = max(0.0, snapshot.timestamp - self._first_stamp)
            try:
                writer.add_step(**step, action=action, grasp_box_pred=prediction)
                self._frames += 1
            except (RoboGraspError, OSError) as exc:
                # Keep draining so the producer never blocks; the episode is marked bad.
                self.error = f"recording failed: {exc}"

    def _finish(self) -> EpisodeWriter | None:
        writer, self._writer = self._writer, None
        if writer is not None and self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=30.0)
            self._thread = None
        return writer

    def stop_and_save(self, success: bool, extra: dict[str, int] | None = None) -> Path | None:
        """Finish the episode; returns the saved file, or None when nothing was recorded."""
        with self._lock:
            writer = self._finish()
            if writer is None:
                return None
            if self._frames == 0 or self.error is not None:
                writer.discard()
                if self.error is None:
                    self.error = "nothing recorded: episode discarded"
                return None
            attrs = {"dropped_frames": self._dropped, **(extra or {})}
            path = writer.save(success, attrs)
            self.last_saved = path
            self.saved.append(path)
            return path

    def discard(self) -> None:
        with self._lock:
            writer = self._finish()
            if writer is not None:
                writer.discard()

    def status(self) -> RecorderStatus:
        return RecorderStatus(
            recording=self.recording, frames=self._frames, dropped=self._dropped,
            seconds=time.monotonic() - self._started if self.recording else 0.0,
            last_saved=self.last_saved, error=self.error,
        )
