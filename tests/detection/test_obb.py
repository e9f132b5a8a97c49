"""Oriented grasp boxes through the detector pipeline: `detector export --obb` writes
Ultralytics OBB labels from the episodes' oriented boxes, `detector train` builds the OBB
model for them (offline, from yolo11n-obb.yaml), and GraspDetector gives rotated boxes in
the schema's form and the axis-aligned boxes around them to every other caller."""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from robograsp.collect import CollectConfig, collect
from robograsp.data import schema
from robograsp.data.reader import EpisodeReader
from robograsp.detection.detector import GraspDetector
from robograsp.detection.export import ExportConfig, export_yolo_dataset
from robograsp.detection.train import DetectorTrainConfig, train_detector
from robograsp.errors import ConfigError
from robograsp.tasks.grasp_box import obb_corners

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def turned_mugs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four PickCup-yaw episodes of the grey mug, each turned another way."""
    out = tmp_path_factory.mktemp("turned_mugs")
    collect(CollectConfig(task="pick_cup_yaw", target="grey_mug", episodes=4, out=out,
                          seed=6), progress=False)
    return out


@pytest.fixture(scope="module")
def obb_dataset(turned_mugs: Path, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("obb") / "yolo"
    return export_yolo_dataset(ExportConfig(dirs=(turned_mugs,), out=out, frames=32,
                                            val_fraction=0.25, obb=True))


def test_obb_export_writes_the_episodes_rotated_boxes_as_corner_labels(
        turned_mugs: Path, obb_dataset) -> None:
    spec = yaml.safe_load(obb_dataset.data_yaml.read_text())
    assert spec["boxes"] == "obb" and list(spec["names"].values()) == list(obb_dataset.names)
    mug = obb_dataset.names.index("grey_mug")
    checked = 0
    for label in sorted((obb_dataset.out / "labels").rglob("*.txt")):
        episode, step = label.stem.rsplit("_", 1)
        rows = [r.split() for r in label.read_text().splitlines()]
        with EpisodeReader(turned_mugs / f"{episode}.hdf5") as ep:
            obbs = ep.array(schema.OBJECT_OBBS)[int(step)]
            info = ep.cameras["front"]
            names = list(ep.meta.class_names)
        want = obbs[names.index("grey_mug")]
        row = next(r for r in rows if int(r[0]) == mug)
        assert len(row) == 9  # class and four corners
        corners = np.array(row[1:], dtype=float).reshape(4, 2) * [info.width, info.height]
        expected = obb_corners(want, info.width, info.height)
        np.testing.assert_allclose(corners, np.clip(expected, 0, [info.width, info.height]),
                                   atol=0.01)
        checked += 1
    assert checked >= 28


def test_an_obb_model_trains_offline_and_gives_rotated_boxes(obb_dataset, turned_mugs: Path,
                                                             tmp_path: Path) -> None:
    cfg = DetectorTrainConfig(data=obb_dataset.data_yaml, out=tmp_path / "run", epochs=2,
                              imgsz=96, batch=8)
    assert cfg.model == "yolo11n-obb.yaml" and cfg.oriented
    result = train_detector(cfg, verbose=False)
    detector = GraspDetector(result.weights, conf=0.0001)
    assert detector.oriented and detector.names == obb_dataset.names
    with EpisodeReader(sorted(turned_mugs.glob("*.hdf5"))[0]) as ep:
        frames = [ep.image("front", t) for t in (0, 10, 20)]
    rotated = detector.detect_all_obb(frames)
    aligned = detector.detect_all(frames)
    assert any(len(r) for r in rotated), "an untrained-looking model: no box at all"
    for r, a in zip(rotated, aligned):
        assert r.shape[1] == 7 and a.shape == (len(r), 6)
        assert np.all((r[:, 5] >= 0) & (r[:, 5] < math.pi)) and np.all(r[:, 3] >= r[:, 4])
        np.testing.assert_array_equal(a[:, 0], r[:, 0])  # the same boxes, same order
    best = detector.detect(frames, classes=["grey_mug"])
    assert best.shape == (3, 6)


def test_obb_needs_version_2_episodes_and_matching_models(turned_mugs: Path, obb_dataset,
                                                          tmp_path: Path,
                                                          tiny_detector: Path) -> None:
    old = tmp_path / "v1"
    old.mkdir()
    source = sorted(turned_mugs.glob("*.hdf5"))
    for path in source[:2]:
        (old / path.name).write_bytes(path.read_bytes())
    with h5py.File(old / source[0].name, "a") as f:
        del f[schema.GRASP_OBB], f[schema.OBJECT_OBBS]
        f.attrs["version"] = 1
    with pytest.raises(ConfigError, match=rf"{source[0].name}: no oriented boxes.*without --obb"):
        export_yolo_dataset(ExportConfig(dirs=(old,), out=tmp_path / "x", frames=8, obb=True))
    # Axis-aligned labels with an OBB model, or an OBB dataset from axis-aligned weights:
    plain = export_yolo_dataset(ExportConfig(dirs=(old,), out=tmp_path / "plain", frames=8))
    with pytest.raises(ConfigError, match="predicts oriented boxes.*--obb"):
        DetectorTrainConfig(data=plain.data_yaml, model="yolo11n-obb.yaml")
    with pytest.raises(ConfigError, match="'detect' model.*needs a 'obb' one"):
        train_detector(DetectorTrainConfig(data=obb_dataset.data_yaml, weights=tiny_detector,
                                           out=tmp_path / "r"), verbose=False)
    with pytest.raises(ConfigError, match="axis-aligned boxes"):
        GraspDetector(tiny_detector).detect_all_obb([np.zeros((96, 96, 3), np.uint8)])
