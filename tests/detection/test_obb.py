"""Oriented grasp boxes through the detector pipeline: `detector export --obb` writes
Ultralytics OBB labels from the episodes' oriented boxes, `detector train` builds the OBB
model for them (offline, from yolo11n-obb.yaml), and GraspDetector gives rotated boxes in
the schema's form and the axis-aligned boxes around them to every other caller."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from robograsp.collect import CollectConfig, collect
from robograsp.data import schema
from robograsp.data.reader import EpisodeReader
from robograsp.data.check import check_dataset
from robograsp.detection.detector import GraspDetector
from robograsp.detection.label import label_episodes, write_predictions
from robograsp.detection.export import ExportConfig, export_yolo_dataset
from robograsp.detection.train import DetectorTrainConfig, train_detector
from robograsp.errors import ConfigError
from robograsp.evaluation.evaluate import EvalConfig, evaluate
from robograsp.policies.config import preset
from robograsp.policies.train import train_policy
from robograsp.tasks.grasp_box import obb_corners, obb_to_box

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


@pytest.fixture(scope="module")
def obb_weights(obb_dataset, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An OBB YOLO11n trained 2 epochs on the turned mugs: real oriented weights for the
    plumbing, not an accurate detector."""
    cfg = DetectorTrainConfig(data=obb_dataset.data_yaml, out=tmp_path_factory.mktemp("obb_run"),
                              epochs=2, imgsz=96, batch=8)
    assert cfg.model == "yolo11n-obb.yaml" and cfg.oriented
    return train_detector(cfg, verbose=False).weights


def test_an_obb_model_trains_offline_and_gives_rotated_boxes(obb_dataset, turned_mugs: Path,
                                                             obb_weights: Path) -> None:
    detector = GraspDetector(obb_weights, conf=0.0001)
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


def _copy(episodes: Path, to: Path) -> Path:
    to.mkdir()
    for path in sorted(episodes.glob("*.hdf5")):
        (to / path.name).write_bytes(path.read_bytes())
    return to


def test_labelling_with_oriented_weights_stores_the_rotated_box_beside_the_aligned_one(
        turned_mugs: Path, obb_weights: Path, tmp_path: Path) -> None:
    root = _copy(turned_mugs, tmp_path / "episodes")
    result = label_episodes(root, obb_weights, conf=0.0001)
    assert result.episodes == 4 and result.detected > 0
    assert check_dataset(root).ok
    for path in sorted(root.glob("*.hdf5")):
        with EpisodeReader(path) as r:
            boxes, obbs = r.array(schema.GRASP_BOX_PRED), r.array(schema.GRASP_OBB_PRED)
            info = r.cameras["front"]
            assert obbs.shape == (len(r), 7)
            for box, obb in zip(boxes, obbs):  # the aligned label is the box around the other
                np.testing.assert_allclose(box, obb_to_box(obb, info.width, info.height))
            found = obbs[obbs[:, 6] > 0]  # class ids are the episode's, not the detector's
            names = [r.meta.class_names[int(c)] for c in found[:, 0]]
            assert set(names) <= set(GraspDetector(obb_weights).names), names
    # Relabelling with axis-aligned weights takes the oriented labels away with the old ones:
    # the two never come from different detectors.
    path = sorted(root.glob("*.hdf5"))[0]
    write_predictions(path, np.tile(np.asarray(schema.NO_BOX), (len(boxes), 1)), Path("plain.pt"))
    with h5py.File(path, "r") as f:
        assert schema.GRASP_BOX_PRED in f and schema.GRASP_OBB_PRED not in f


def test_a_policy_reading_the_angle_trains_on_oriented_labels_and_runs_on_oriented_boxes(
        turned_mugs: Path, obb_weights: Path, tiny_detector: Path, tmp_path: Path) -> None:
    root = _copy(turned_mugs, tmp_path / "episodes")
    label_episodes(root, obb_weights, conf=0.0001)
    p = preset("quick", "robograsp")
    run = train_policy(sorted(root.glob("*.hdf5")),
                       replace(p.policy, box_angle=True, box_source="pred"),
                       replace(p.train, steps=2, checkpoint_every=2), tmp_path / "run",
                       progress=False)
    cfg = EvalConfig(checkpoint=run.checkpoint, task="pick_cup_yaw", target="grey_mug",
                     episodes=1, detector=obb_weights, max_seconds=1.0,
                     placements="held-out")
    # A low threshold, so this 2-epoch model's oriented boxes reach the policy.
    result = evaluate(cfg, progress=False, detector=GraspDetector(obb_weights, conf=0.0001))
    assert result.box_source == "detector"
    assert result.total().episodes == 1 and result.total().errors == 0, result.rollouts
    assert result.total().detections > 0
    with pytest.raises(ConfigError, match="reads the grasp box's angle.*axis-aligned"):
        evaluate(replace(cfg, detector=tiny_detector), progress=False)


def test_the_live_detector_with_oriented_weights_gives_and_draws_rotated_boxes(
        obb_weights: Path) -> None:
    from robograsp.collect import demo_scene
    from robograsp.sim.observe import observe
    from robograsp.sim.robot_spec import load_robot_spec
    from robograsp.sim.twin import Twin
    from robograsp.tasks.registry import get_task
    from teleop_app.perception.live_detector import LiveDetector
    from robograsp.detection.draw import draw_boxes
    from teleop_app.perception.overlay import draw_detections

    task = get_task("pick_cup_yaw")
    placement = demo_scene(task, "grey_mug", 0, 0)[1]
    with Twin(load_robot_spec("rg6"), task, "grey_mug", placement) as twin:
        snapshot = observe(twin)
    names = tuple(task.class_names)
    live = LiveDetector(GraspDetector(obb_weights, conf=0.0001), lambda: names)
    assert live.oriented and live.best_boxes()[1] is not None  # NO_OBB before any frame
    live.start()
    try:
        live.on_snapshot(snapshot)
        deadline = time.monotonic() + 60
        while live.latest() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        found = live.latest()
    finally:
        live.stop()
    assert found is not None and live.error is None, live.error
    assert found.obbs is not None and len(found.obbs) == len(found.boxes) > 0
    front = snapshot.images["front"]
    h, w = front.shape[:2]
    for obb, box in zip(found.obbs, found.boxes):  # row for row, in the task's class ids
        np.testing.assert_allclose(box, obb_to_box(obb, w, h))
    best, best_obb = live.best_boxes()
    np.testing.assert_allclose(best, obb_to_box(best_obb, w, h))
    # Drawn as rotated boxes on the dashboard's and the headset's front feed.
    drawn = draw_detections(front, snapshot, found, names)
    assert not np.array_equal(drawn, draw_boxes(front, found.boxes, names,
                                                highlight=int(best[0]), confidence=True))


def test_an_angle_reading_policy_runs_in_the_app_on_its_oriented_live_detector(
        turned_mugs: Path, obb_weights: Path, tiny_detector: Path, tmp_path: Path) -> None:
    from teleop_app.policy_run.runner import RunConfig
    from tests.teleop_app.conftest import start_app, train_quick_policy

    run = train_quick_policy(tmp_path / "policy", task="pick_cup_yaw", target="grey_mug",
                             box_angle=True)
    for weights, works in ((obb_weights, True), (tiny_detector, False)):
        app = start_app(tmp_path / f"app_{works}", task="pick_cup_yaw", target="grey_mug",
                        detector=weights)
        try:
            app.runner.start(RunConfig(run, box="detector", record=True))
            # Five policy steps and five recorded frames: frames are recorded at the camera
            # rate, so on a loaded machine the episode had 4 when the fifth step was taken.
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not (
                    app.runner.state == "error"
                    or (app.runner.policy_steps >= 5 and app.status()["frames"] >= 5)):
                time.sleep(0.05)
            if works:  # the live detector's rotated box reaches the policy
                assert app.runner.policy_steps >= 5, app.runner.error
                assert app.runner.box_source == "detector" and app.runner.obb is not None
            else:  # axis-aligned live boxes: refused, with the reason
                assert app.runner.state == "error"
                assert "axis-aligned" in (app.runner.error or ""), app.runner.error
            saved = app.runner.stop()
        finally:
            app.stop()
        if works:  # and the episode keeps the rotated boxes beside the aligned ones
            assert saved is not None and check_dataset(saved.parent).ok
            with EpisodeReader(saved) as ep:
                info = ep.cameras["front"]
                boxes, obbs = ep.array(schema.GRASP_BOX_PRED), ep.array(schema.GRASP_OBB_PRED)
            assert len(obbs) == len(boxes) >= 5
            for box, obb in zip(boxes, obbs):
                np.testing.assert_allclose(box, obb_to_box(obb, info.width, info.height))
