"""`robograsp detector label`: detector predictions for every frame of every episode.

Predictions go to /observations/grasp_box_pred (same layout as grasp_box, class ids in the
episode's class_names), and an oriented detector's boxes also to
/observations/grasp_obb_pred (grasp_box_pred is then the axis-aligned box around each); the
ground truth is never touched. Each episode is rewritten as a
copy that replaces the original with one atomic rename, so a crash mid-way leaves the
original as it was and re-running replaces old predictions whole.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from tqdm import tqdm

from robograsp.data import schema
from robograsp.data.check import check_dataset
from robograsp.data.reader import EpisodeReader
from robograsp.detection.detector import GraspDetector, box_classes
from robograsp.errors import ConfigError, EpisodeError
from robograsp.tasks.registry import get_task


@dataclass(frozen=True)
class LabelResult:
    episodes: int
    frames: int
    detected: int

    def to_json(self) -> dict[str, object]:
        return {"episodes": self.episodes, "frames": self.frames,
                "detected_fraction": self.detected / self.frames if self.frames else 0.0}


def predict_episode(detector: GraspDetector, path: Path, camera: str, batch: int
                    ) -> tuple[np.ndarray, np.ndarray | None]:
    """(T, 6) predictions for one episode, in its own class ids, and for an oriented
    detector the (T, 7) oriented boxes they are drawn around (else None).

    As at inference: for a prompted task only the prompt's (the target's) class counts;
    otherwise the most confident box of any class the episode knows.
    """
    with EpisodeReader(path) as r:
        if camera not in r.camera_names:
            raise EpisodeError(path, f"no camera {camera!r}; cameras: {', '.join(r.camera_names)}")
        names = list(r.meta.class_names)
        task = get_task(r.meta.task)
        known = [n for n in names if n in detector.names]
        if not known:
            raise ConfigError(f"{path}: none of its classes ({', '.join(names)}) is known to "
                              f"the detector ({', '.join(detector.names)})")
        classes = box_classes(task.prompted, r.meta.target, names, detector.names)
        out = np.tile(np.asarray(schema.NO_BOX), (len(r), 1))
        obbs = np.tile(np.asarray(schema.NO_OBB), (len(r), 1)) if detector.oriented else None
        for start in range(0, len(r), batch):
            frames = [r.image(camera, t) for t in range(start, min(len(r), start + batch))]
            boxes, rotated = (detector.detect(frames, classes), None) if obbs is None else \
                detector.detect_oriented(frames, classes)
            for i, box in enumerate(boxes):
                if box[5] > 0:
                    cls = names.index(detector.names[int(box[0])])
                    out[start + i] = [cls, *box[1:]]
                    if rotated is not None and obbs is not None:
                        obbs[start + i] = [cls, *rotated[i][1:]]
        return out, obbs


def write_predictions(path: Path, boxes: np.ndarray, weights: Path,
                      obbs: np.ndarray | None = None) -> None:
    """Replace /observations/grasp_box_pred (and grasp_obb_pred: written when `obbs` is
    given, else removed, so the two always come from the same weights) in `path`
    atomically (copy, write, rename)."""
    tmp = path.with_name(f".{path.name}.labeling")
    shutil.copy2(path, tmp)
    try:
        with h5py.File(tmp, "r+") as f:
            for name in (schema.GRASP_BOX_PRED, schema.GRASP_OBB_PRED):
                if name in f:
                    del f[name]
            ds = f.create_dataset(schema.GRASP_BOX_PRED, data=boxes.astype(np.float64))
            ds.attrs["weights"] = str(weights)
            if obbs is not None:
                ds = f.create_dataset(schema.GRASP_OBB_PRED, data=obbs.astype(np.float64))
                ds.attrs["weights"] = str(weights)
                # An oriented box is a version-2 array: a version-1 file that gains one is
                # a version-2 file (the versions differ by the optional boxes alone).
                f.attrs["version"] = max(int(f.attrs["version"]), 2)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def label_episodes(root: Path, weights: Path, camera: str = "front", batch: int = 16,
                   device: str = "cpu", progress: bool = False, conf: float = 0.25
                   ) -> LabelResult:
    """Label every readable episode under `root`; conf: the detector's minimum confidence
    (GraspDetector's default, as the app's live detector and evaluation use it)."""
    detector = GraspDetector(weights, device=device, conf=conf)
    report = check_dataset(root, decode_images=False)
    if not report.good:
        raise ConfigError(f"{root}: no readable episodes to label")
    frames = detected = 0
    for path in tqdm(report.good, desc="label", unit="ep", disable=not progress):
        boxes, obbs = predict_episode(detector, path, camera, batch)
        write_predictions(path, boxes, Path(weights), obbs)
        frames += len(boxes)
        detected += int((boxes[:, 5] > 0).sum())
    return LabelResult(len(report.good), frames, detected)
