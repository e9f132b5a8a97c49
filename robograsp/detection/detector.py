"""GraspDetector: frames in, the best grasp box per frame out.

Used by `detector label`, evaluation and the app. Boxes follow the episode schema's
layout (class_id, cx, cy, w, h, confidence), with class ids indexing `names` (the
detector's own classes; map by name when writing into an episode).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from robograsp.data.schema import NO_BOX
from robograsp.detection.offline import load_yolo
from robograsp.errors import ConfigError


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

    def detect_all(self, frames: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Every box per frame: a list of (K_i, 6) arrays, highest confidence first.

        frames: (H, W, 3) uint8 RGB images.
        """
        if not frames:
            return []
        for i, f in enumerate(frames):
            if f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8:
                raise ConfigError(f"frame {i}: expected (H, W, 3) uint8 RGB, got "
                                  f"{f.shape} {f.dtype}")
        bgr = [cv2.cvtColor(f, cv2.COLOR_RGB2BGR) for f in frames]
        results = self.model.predict(bgr, imgsz=self.imgsz, conf=self.conf,
                                     device=self.device, verbose=False)
        out = []
        for r in results:
            b = r.boxes
            if b is None or len(b) == 0:
                out.append(np.zeros((0, 6)))
                continue
            rows = np.concatenate([b.cls.cpu().numpy()[:, None], b.xywhn.cpu().numpy(),
                                   b.conf.cpu().numpy()[:, None]], axis=1).astype(np.float64)
            out.append(rows[np.argsort(-rows[:, 5])])
        return out

    def detect(self, frames: Sequence[np.ndarray], classes: Sequence[str] | None = None
               ) -> np.ndarray:
        """(B, 6): the highest-confidence box per frame, among `classes` if given; NO_BOX
        (confidence 0) where there is none."""
        allowed = None if classes is None else {self.class_id(c) for c in classes}
        best = np.tile(np.asarray(NO_BOX), (len(frames), 1))
        for i, rows in enumerate(self.detect_all(frames)):
            for row in rows:
                if allowed is None or int(row[0]) in allowed:
                    best[i] = row
                    break
        return best
