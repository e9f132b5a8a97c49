"""GraspDetector: frames in, the best grasp box per frame out.

Used by `detector label`, evaluation and the app. Boxes follow the episode schema's
layout (class_id, cx, cy, w, h, confidence), with class ids indexing `names` (the
detector's own classes; map by name when writing into an episode). An oriented-box model
(`detector export --obb`, yolo11n-obb) gives the same axis-aligned boxes, around its
rotated ones, to every caller of `detect` / `detect_all`, and the rotated ones themselves
(schema.OBB_FIELDS) through `detect_all_obb`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from robograsp.data.schema import NO_BOX, NO_OBB, OBB_CENTRE_BOUNDS, OBB_SIDE_BOUNDS
from robograsp.detection.offline import load_yolo
from robograsp.errors import ConfigError
from robograsp.tasks.grasp_box import obb_to_box

TASKS = ("detect", "obb")


def box_classes(prompted: bool, target: str, task_classes: Sequence[str],
                known: Sequence[str]) -> list[str]:
    """The one rule for which detector classes may give the grasp box, in labelling,
    evaluation and live policy runs alike: for a prompted task the prompt's (the target's)
    class; otherwise the most confident box of any class of the task the detector knows.
    Unprompted, the target's identity is not used: a policy evaluated with boxes filtered to
    it would meet better boxes than the ones it was trained on."""
    if prompted:
        return [target]
    return [c for c in task_classes if c in known]


class GraspDetector:
    """A trained YOLO11 grasp-box detector.

    weights: a local .pt checkpoint (nothing is downloaded), unpickled only with
    Ultralytics' restricted loader: a file that would run code raises UnsafeWeightsError.
    imgsz: inference size [px]; default the size it was trained at.
    conf: minimum confidence of a box.
    """

    def __init__(self, weights: str | Path, device: str = "cpu", imgsz: int | None = None,
                 conf: float = 0.25) -> None:
        self.model = load_yolo(Path(weights), "detector weights")
        if self.model.task not in TASKS:
            raise ConfigError(f"detector weights {weights}: a {self.model.task!r} model; a "
                              f"grasp detector is one of {', '.join(TASKS)}")
        self.oriented = self.model.task == "obb"
        names = self.model.names
        self.names: tuple[str, ...] = tuple(names[i] for i in sorted(names))
        self.imgsz = int(imgsz or self.model.overrides.get("imgsz") or 320)
        self.device = device
        self.conf = conf

    def class_id(self, name: str) -> int:
        if name not in self.names:
            raise ConfigError(f"class {name!r} unknown to the detector; it knows: "
                              f"{', '.join(self.names)}")
        return self.names.index(name)

    def _predict(self, frames: Sequence[np.ndarray]) -> list:
        for i, f in enumerate(frames):
            if f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8:
                raise ConfigError(f"frame {i}: expected (H, W, 3) uint8 RGB, got "
                                  f"{f.shape} {f.dtype}")
        bgr = [cv2.cvtColor(f, cv2.COLOR_RGB2BGR) for f in frames]
        return self.model.predict(bgr, imgsz=self.imgsz, conf=self.conf,
                                  device=self.device, verbose=False)

    def detect_all(self, frames: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Every box per frame: a list of (K_i, 6) arrays, highest confidence first (an
        oriented model's boxes as the axis-aligned boxes around them).

        frames: (H, W, 3) uint8 RGB images.
        """
        if not frames:
            return []
        if self.oriented:
            return [np.array([obb_to_box(row, f.shape[1], f.shape[0]) for row in rows]
                             ).reshape(-1, 6)
                    for f, rows in zip(frames, self.detect_all_obb(frames))]
        out = []
        for r in self._predict(frames):
            b = r.boxes
            if b is None or len(b) == 0:
                out.append(np.zeros((0, 6)))
                continue
            rows = np.concatenate([b.cls.cpu().numpy()[:, None], b.xywhn.cpu().numpy(),
                                   b.conf.cpu().numpy()[:, None]], axis=1).astype(np.float64)
            out.append(rows[np.argsort(-rows[:, 5])])
        return out

    def detect_all_obb(self, frames: Sequence[np.ndarray]) -> list[np.ndarray]:
        """An oriented model's boxes per frame: (K_i, 7) arrays (schema.OBB_FIELDS: centre
        by width and height, sides by the width, w >= h, angle in [0, pi)), highest
        confidence first."""
        if not self.oriented:
            raise ConfigError("these detector weights predict axis-aligned boxes; train on a "
                              "dataset exported with `detector export --obb` for oriented ones")
        out = []
        for f, r in zip(frames, self._predict(frames)):
            b = r.obb
            if b is None or len(b) == 0:
                out.append(np.zeros((0, 7)))
                continue
            height, width = f.shape[:2]
            cx, cy, w, h, angle = b.xywhr.cpu().numpy().astype(np.float64).T
            swap = h > w  # the schema's form: w the long side, its angle in [0, pi)
            w, h = np.where(swap, h, w), np.where(swap, w, h)
            angle = np.where(swap, angle + np.pi / 2, angle) % np.pi
            rows = np.stack([b.cls.cpu().numpy().astype(np.float64), cx / width, cy / height,
                             w / width, h / width, angle,
                             b.conf.cpu().numpy().astype(np.float64)], axis=1)
            # An oriented box is not clipped to the image as an axis-aligned one is; one
            # far outside it (seen from an undertrained model: 5 image widths wide) is no
            # grasp box, and stored it would make the episode fail its check.
            lo, hi = OBB_CENTRE_BOUNDS
            keep = ((rows[:, 1:3] >= lo) & (rows[:, 1:3] <= hi)).all(axis=1) \
                & (rows[:, 3] <= OBB_SIDE_BOUNDS[1])
            rows = rows[keep]
            out.append(rows[np.argsort(-rows[:, 6])])
        return out

    def _best(self, per_frame: list[np.ndarray], classes: Sequence[str] | None,
              none: tuple[float, ...]) -> np.ndarray:
        """The first (most confident) row per frame among `classes` if given, else `none`."""
        allowed = None if classes is None else {self.class_id(c) for c in classes}
        best = np.tile(np.asarray(none), (len(per_frame), 1))
        for i, rows in enumerate(per_frame):
            for row in rows:
                if allowed is None or int(row[0]) in allowed:
                    best[i] = row
                    break
        return best

    def detect_obb(self, frames: Sequence[np.ndarray], classes: Sequence[str] | None = None
                   ) -> np.ndarray:
        """(B, 7): an oriented model's highest-confidence box per frame, among `classes` if
        given; NO_OBB (confidence 0) where there is none."""
        return self._best(self.detect_all_obb(frames), classes, NO_OBB)

    def detect_oriented(self, frames: Sequence[np.ndarray],
                        classes: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(B, 6), (B, 7): an oriented model's best rotated box per frame (`detect_obb`)
        and the axis-aligned box around each, from one forward pass."""
        obbs = self.detect_obb(frames, classes)
        boxes = np.array([obb_to_box(o, f.shape[1], f.shape[0]) for o, f in zip(obbs, frames)])
        return boxes.reshape(-1, 6), obbs

    def detect(self, frames: Sequence[np.ndarray], classes: Sequence[str] | None = None
               ) -> np.ndarray:
        """(B, 6): the highest-confidence box per frame, among `classes` if given; NO_BOX
        (confidence 0) where there is none."""
        return self._best(self.detect_all(frames), classes, NO_BOX)
