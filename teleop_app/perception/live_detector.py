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

from robograsp.data.schema import NO_BOX, NO_OBB
from robograsp.detection.detector import GraspDetector
from robograsp.sim.observe import Observation
from robograsp.tasks.grasp_box import obb_to_box
from teleop_app.timing import RateMeter

ClassNames = Callable[[], tuple[str, ...]]


@dataclass(frozen=True)
class LiveBoxes:
    """Detections on one frame, in the current task's class ids.

    boxes: (K, 6) every box, most confident first; best: (6,) the top box of `classes`
    (NO_BOX when none); stamp: the frame's timestamp [s]; latency_ms: frame -> result.
    An oriented detector's also: obbs (K, 7), the rotated boxes `boxes` are drawn around
    (row for row), and best_obb (7,) (NO_OBB when none); None for an axis-aligned one.
    """

    boxes: np.ndarray
    best: np.ndarray
    stamp: float
    latency_ms: float
    obbs: np.ndarray | None = None
    best_obb: np.ndarray | None = None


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

    @property
    def oriented(self) -> bool:
        """Its detector gives rotated boxes (LiveBoxes.obbs, best_obb)."""
        return self.detector.oriented

    def best_box(self) -> np.ndarray:
        """(6,) the newest best box, or NO_BOX before the first detection."""
        latest = self._latest
        return latest.best.copy() if latest is not None else np.asarray(NO_BOX)

    def best_boxes(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The newest best box (6,) and, from an oriented detector, the rotated box (7,)
        it is drawn around (NO_OBB before the first detection; None: axis-aligned), read
        from one result so the two always belong together."""
        latest = self._latest
        if latest is None:
            return np.asarray(NO_BOX), (np.asarray(NO_OBB) if self.oriented else None)
        return latest.best.copy(), (None if latest.best_obb is None else
                                    latest.best_obb.copy())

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
        oriented = self.detector.oriented
        # One forward pass either way: an oriented model's axis-aligned boxes are the
        # ones around its rotated boxes, row for row.
        rows = self.detector.detect_all_obb([image])[0] if oriented else \
            self.detector.detect_all([image])[0]
        mapped = []
        for row in rows:
            name = self.detector.names[int(row[0])]
            if name in names:
                row = row.copy()
                row[0] = names.index(name)
                mapped.append(row)
        width = 7 if oriented else 6
        found = np.array(mapped).reshape(-1, width) if mapped else np.zeros((0, width))
        obbs = found if oriented else None
        boxes = (np.array([obb_to_box(o, image.shape[1], image.shape[0]) for o in found])
                 .reshape(-1, 6) if oriented else found)
        best = np.asarray(NO_BOX, dtype=np.float64)
        best_obb = np.asarray(NO_OBB, dtype=np.float64) if oriented else None
        wanted = names.index(self.prompt_class) if self.prompt_class in names else None
        for i, row in enumerate(boxes):
            if row[5] > 0 and (wanted is None or int(row[0]) == wanted):
                best = row.copy()
                if obbs is not None:
                    best_obb = obbs[i].copy()
                break
        return LiveBoxes(boxes, best, stamp, (time.monotonic() - arrived) * 1000.0, obbs,
                         best_obb)
