"""The live detector in the running app: its own rate, boxes in /api/status, and the
recorded episode carries one prediction per step next to the ground truth."""

from __future__ import annotations

import time
from pathlib import Path

import h5py
import numpy as np

from robograsp.data import schema
from robograsp.data.check import check_dataset
from tests.teleop_app.conftest import start_app


def test_live_boxes_are_shown_and_recorded(tmp_path: Path, tiny_detector: Path) -> None:
    app = start_app(tmp_path, task="pick_goods", detector=tiny_detector)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (app.status()["detector_hz"] or 0) > 0:
            time.sleep(0.1)
        status = app.status()
        assert status["detector_hz"] > 0
        assert len(status["detector_box"]) == 6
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
