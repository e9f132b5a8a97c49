"""Detector pipeline on real twin episodes: export split, offline training from the model
YAML, labelling every frame, and clear errors on bad input."""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from robograsp.collect import CollectConfig, collect
from robograsp.data import schema
from robograsp.data.check import check_dataset
from robograsp.data.reader import EpisodeReader
from robograsp.detection.detector import GraspDetector
from robograsp.detection.export import ExportConfig, export_yolo_dataset
from robograsp.detection.label import label_episodes
from robograsp.detection.train import DetectorTrainConfig, train_detector
from robograsp.errors import ConfigError
from tests.boxes import box_iou

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("episodes")
    collect(CollectConfig(task="pick_goods", episodes=5, out=out, seed=3), progress=False)
    return out


@pytest.fixture
def no_network(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[object]]:
    """Fail any connection attempt off loopback, and record it."""
    attempts: list[object] = []
    real_connect = socket.socket.connect

    def guarded(self: socket.socket, address: object) -> object:
        host = address[0] if isinstance(address, tuple) else str(address)
        if isinstance(host, str) and host not in ("127.0.0.1", "::1", "localhost"):
            attempts.append(address)
            raise OSError(f"network disabled in this test (tried {address})")
        return real_connect(self, address)  # type: ignore[arg-type]

    monkeypatch.setattr(socket.socket, "connect", guarded)
    yield attempts


def test_export_splits_by_episode_with_target_labels(episodes: Path, tmp_path: Path) -> None:
    result = export_yolo_dataset(ExportConfig(dirs=(episodes,), out=tmp_path / "yolo",
                                              frames=40, val_fraction=0.4))
    assert set(result.train_episodes).isdisjoint(result.val_episodes)
    assert len(result.train_episodes) + len(result.val_episodes) == 5
    for split, eps in (("train", result.train_episodes), ("val", result.val_episodes)):
        stems = {p.stem.rsplit("_", 1)[0] for p in (tmp_path / "yolo" / "images" / split).glob("*.jpg")}
        assert stems == {Path(e).stem for e in eps}  # every image belongs to its split's episodes
    data = yaml.safe_load(result.data_yaml.read_text())
    assert list(data["names"].values()) == ["chocolate_bar", "biscuit_pack", "mnm_box",
                                            "tissue_pack"]
    label = next((tmp_path / "yolo" / "labels" / "train").glob("*.txt")).read_text().split("\n")
    rows = [r.split() for r in label if r]
    assert len(rows) == 4 and all(len(r) == 5 for r in rows)
    assert all(0 < float(v) < 1 for r in rows for v in r[1:])
    split = json.loads((tmp_path / "yolo" / "split.json").read_text())
    assert set(split["val"]) == set(result.val_episodes)


def test_train_offline_from_yaml_then_label(episodes: Path, tmp_path: Path,
                                            no_network: list[object]) -> None:
    data = export_yolo_dataset(ExportConfig(dirs=(episodes,), out=tmp_path / "yolo",
                                            frames=30, val_fraction=0.4)).data_yaml
    result = train_detector(DetectorTrainConfig(data=data, out=tmp_path / "run", epochs=2,
                                                imgsz=96, batch=8), verbose=False)
    assert result.weights.is_file()
    assert 0.0 <= result.map50 <= 1.0 and 0.0 <= result.map50_95 <= result.map50 + 1e-9
    assert not no_network, f"training tried the network: {no_network}"

    before = {}
    for path in sorted(episodes.glob("*.hdf5")):
        with h5py.File(path) as f:
            before[path] = f[schema.GRASP_BOX][()]
    labelled = label_episodes(episodes, result.weights, batch=16)
    assert labelled.episodes == 5
    for path, gt in before.items():
        with h5py.File(path) as f:
            pred = f[schema.GRASP_BOX_PRED][()]
            np.testing.assert_array_equal(f[schema.GRASP_BOX][()], gt)  # ground truth kept
        assert pred.shape == gt.shape
        assert np.all((pred[:, 5] >= 0) & (pred[:, 5] <= 1))
    # Re-running replaces the predictions (same shape, no second dataset, no temp files).
    label_episodes(episodes, result.weights, batch=16)
    assert check_dataset(episodes).ok
    assert not list(episodes.glob(".*labeling"))

    detector = GraspDetector(result.weights)
    frame = np.zeros((240, 320, 3), np.uint8)
    assert detector.detect([frame]).shape == (1, 6)
    with pytest.raises(ConfigError, match="frame 0"):
        detector.detect([np.zeros((240, 320), np.uint8)])
    with pytest.raises(ConfigError, match="unknown to the detector"):
        detector.detect([frame], classes=["teapot"])


def test_bad_inputs_name_the_problem(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        GraspDetector(tmp_path / "missing.pt")
    with pytest.raises(ConfigError, match="dataset YAML"):
        DetectorTrainConfig(data=tmp_path / "nowhere")
    empty = tmp_path / "empty"
    (empty / "images" / "train").mkdir(parents=True)
    (empty / "images" / "val").mkdir(parents=True)
    (empty / "data.yaml").write_text(yaml.safe_dump({"path": str(empty), "train": "images/train",
                                                     "val": "images/val", "names": {0: "x"}}))
    with pytest.raises(ConfigError, match="no images"):
        DetectorTrainConfig(data=empty)
    (empty / "images" / "train" / "a.jpg").write_bytes(b"x")
    (empty / "images" / "val" / "a.jpg").write_bytes(b"x")
    with pytest.raises(ConfigError, match="multiple of 32"):
        DetectorTrainConfig(data=empty, imgsz=100)
    with pytest.raises(ConfigError, match="model YAML"):
        DetectorTrainConfig(data=empty, model="yolo11n.pt")
    with pytest.raises(ConfigError, match="at least 2 episodes"):
        export_yolo_dataset(ExportConfig(dirs=(tmp_path,), out=tmp_path / "y"))


def test_validation_split_is_stratified_by_target() -> None:
    from robograsp.detection.export import stratified_val

    groups = [f"target{i % 5}" for i in range(50)]  # collect's round-robin schedule
    for seed in range(5):
        val = stratified_val(groups, 0.2, seed)
        assert len(val) == 10
        assert sorted(groups[i] for i in val) == sorted([f"target{k}" for k in range(5)] * 2)
    groups = ["a"] * 6 + ["b"] * 2 + ["c"]  # a target with one episode stays in training
    for seed in range(5):
        val = stratified_val(groups, 0.2, seed)
        assert len(val) == 2 and 8 not in val and any(groups[i] == "a" for i in val)
    assert stratified_val(["a"], 0.2, 0) == set()


def test_a_detector_trained_long_enough_finds_the_block_in_episodes_it_never_saw(
        found_detector: dict[str, object], tmp_path: Path) -> None:
    """Recall at IoU 0.5 on every 5th frame of 4 expert episodes of another seed (images the
    detector never saw; the block is in view in every frame), at the app's default
    confidence 0.25: 37 of 37 with this fixture when this was written (36 of 37 with the
    earlier 20-episode one).
    A detector that finds nothing, or puts its boxes in the wrong place, fails."""
    assert found_detector["map50"] >= 0.9, found_detector
    config = found_detector["config"]
    fresh = collect(CollectConfig(task="pick_big", episodes=4, out=tmp_path, seed=12345),
                    progress=False)
    detector = GraspDetector(found_detector["weights"])
    ious = []
    for path in fresh.paths:
        with EpisodeReader(path) as ep:
            assert ep.meta.seed != config["seed"]
            truth = ep.array(schema.GRASP_BOX)
            steps = np.flatnonzero(truth[:, 5] > 0)[::5]
            found = detector.detect([ep.image("front", int(t)) for t in steps],
                                    classes=[ep.meta.target])
        ious += [box_iou(g, f) if f[5] > 0 else 0.0 for g, f in zip(truth[steps], found)]
    print(f"found at IoU >= 0.5: {sum(iou >= 0.5 for iou in ious)} of {len(ious)}")
    assert len(ious) >= 30
    assert sum(iou >= 0.5 for iou in ious) >= 0.9 * len(ious), [round(v, 2) for v in ious]
