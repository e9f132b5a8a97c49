"""The live detector in the running app: its own rate, boxes in /api/status, the recorded
episode carries one prediction per step next to the ground truth, and a detector trained
long enough puts those predictions on the object in scene after scene."""

from __future__ import annotations

import time
from pathlib import Path

import h5py
import numpy as np

from robograsp.data import schema
from robograsp.data.check import check_dataset
from tests.boxes import box_iou
from tests.teleop_app.conftest import start_app


def _wait_for_detector(app) -> None:
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not (app.status()["detector_hz"] or 0) > 0:
        time.sleep(0.1)
    assert app.status()["detector_hz"] > 0, "the live detector never produced a result"


def test_live_boxes_are_shown_and_recorded(tmp_path: Path, tiny_detector: Path) -> None:
    app = start_app(tmp_path, task="pick_goods", detector=tiny_detector)
    try:
        _wait_for_detector(app)
        assert len(app.status()["detector_box"]) == 6
        app.start_recording()
        time.sleep(1.5)
        path = app.stop_and_save("failure")
    finally:
        app.stop()
    assert path is not None and check_dataset(path.parent).ok
    with h5py.File(path) as f:
        pred = f[schema.GRASP_BOX_PRED][()]
        gt = f[schema.GRASP_BOX][()]
    assert pred.shape == gt.shape and len(pred) >= 5
    assert np.all((pred[:, 5] >= 0) & (pred[:, 5] <= 1))
    assert np.all(gt[:, 5] == 1.0)  # the ground truth is still there, untouched


SCENES = 6


def test_a_trained_detector_puts_the_live_box_on_the_block_scene_after_scene(
        tmp_path: Path, found_detector: dict[str, object]) -> None:
    """What an operator sees on the dashboard and what the episode stores: with the
    `found_detector` weights, the live box lands on the big block (IoU >= 0.5 with the
    twin's ground truth) in most steps of most of 6 scenes, each a fresh placement drawn
    by the save's scene reset: 6 of 6 when this was written. Up to two may be missed (the
    fixture found the block in 59 of 60 home scenes of unseen placements, and training on
    a fresh clone is not bit-identical); a detector that finds nothing, or boxes in the
    wrong coordinates, misses them all."""
    app = start_app(tmp_path, task="pick_big", detector=found_detector["weights"])
    per_scene: list[float] = []
    try:
        _wait_for_detector(app)
        for _ in range(SCENES):
            app.start_recording()
            time.sleep(1.5)
            path = app.stop_and_save("failure")  # saves, then draws the next placement
            assert path is not None, app.session.message
            with h5py.File(path) as f:
                pred, gt = f[schema.GRASP_BOX_PRED][()], f[schema.GRASP_BOX][()]
            # The first steps may still carry the previous scene's box: the detector runs
            # at its own rate, a frame behind.
            found = [box_iou(g, p) >= 0.5 if p[5] > 0 else False for g, p in zip(gt, pred)]
            per_scene.append(float(np.mean(found[len(found) // 3:])))
    finally:
        app.stop()
    print("share of steps with the box on the block, per scene:", per_scene)
    hit = [share >= 0.5 for share in per_scene]
    assert sum(hit) >= SCENES - 2, f"share of steps with the box on the block: {per_scene}"
