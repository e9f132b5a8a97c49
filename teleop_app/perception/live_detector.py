"""The grasp detector, live: always on the newest front frame, never a queue.

Snapshots arrive on the camera rig's thread and only replace a one-slot mailbox; the
detector thread takes whatever is newest when it is free, so a slow detector lowers its
own rate and never delays the cameras, the control loop or the recorder.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robograsp.data.schema import NO_BOX
from robograsp.detection.detector import GraspDetector
from robograsp.sim.observe import Observation
from teleop_app.timing import RateMeter

ClassNames = Callable[[], tuple[str, ...]]


@dataclass(frozen=True)
class LiveBoxes:
    """Detections on one frame, in the current task's class ids.

    boxes: (K, 6) every box, most confident first; best: (6,) the top box of `classes`
    (NO_BOX when none); stamp: the frame's timestamp [s]; latency_ms: frame -> result.
    """

    boxes: np.ndarray
    best: np.ndarray
    stamp: float
    latency_ms: float


class LiveDetector:
    def __init__(self, detector: GraspDetector, class_names: ClassNames,
                 camera: str = "front") -> None:
        self.detector = detector
        self.camera = camera
        self._class_names = class_names
        self._mailbox: tuple[Observation, float] | None = None
        self._wake = threading.Condition()
        self._latest: LiveBoxes | None = None
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self.rate = RateMeter(window=2.0)
        self.error: str | None = None
        self.prompt_class: str | None = None  # restrict "best" to this class (prompts)

    def on_snapshot(self, snapshot: Observation) -> None:
        with self._wake:
            self._mailbox = (snapshot, time.monotonic())
            self._wake.notify()

    def latest(self) -> LiveBoxes | None:
        return self._latest

    def best_box(self) -> np.ndarray:
        """(6,) the newest best box, or NO_BOX before the first detection."""
        latest = self._latest
        return latest.best.copy() if latest is not None else np.asarray(NO_BOX)

    def start(self) -> None:
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="live-detector", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running.clear()
        with self._wake:
            self._wake.notify()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _run(self) -> None:
        while self._running.is_set():
            with self._wake:
                while self._mailbox is None and self._running.is_set():
                    self._wake.wait(timeout=0.5)
                item, self._mailbox = self._mailbox, None
            if item is None:
                continue
            snapshot, arrived = item
            image = snapshot.images.get(self.camera)
            if image is None:
                continue
            try:
                self._latest = self._detect(image, snapshot.timestamp, arrived)
                self.rate.tick(time.monotonic())
                self.error = None
            except Exception as exc:  # noqa: BLE001 - shown on the dashboard, never fatal
                self.error = f"detector: {exc}"

    def _detect(self, image: np.ndarray, stamp: float, arrived: float) -> LiveBoxes:
        names = self._class_names()
        rows = self.detector.detect_all([image])[0]
        mapped = []
        for row in rows:
            name = self.detector.names[int(row[0])]
            if name in names:
                row = row.copy()
                row[0] = names.index(name)
                mapped.append(row)
        boxes = np.array(mapped) if mapped else np.zeros((0, 6))
        best = np.asarray(NO_BOX, dtype=np.float64)
        wanted = names.index(self.prompt_class) if self.prompt_class in names else None
        for row in boxes:
            if wanted is None or int(row[0]) == wanted:
                best = row.copy()
                break
        return LiveBoxes(boxes, best, stamp, (time.monotonic() - arrived) * 1000.0)
