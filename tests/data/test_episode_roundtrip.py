"""EpisodeWriter / EpisodeReader: round trip, exclusive naming, discard and validation."""

from __future__ import annotations

import errno
import os
import re
from datetime import datetime
from pathlib import Path

import h5py
import numpy as np
import pytest

from robograsp.data import schema
from robograsp.data.check import check_dataset, check_episode, dataset_info
from robograsp.data.meta import CameraInfo, EpisodeMeta
from robograsp.data.reader import EpisodeReader, open_episode
from robograsp.data.writer import EpisodeWriter
from robograsp.errors import ConfigError, EpisodeError

N_STEPS = 5
FPS = 10.0


def make_meta(task: str = "pick_cup", **overrides: object) -> EpisodeMeta:
    fields: dict[str, object] = dict(
        task=task, target="grey_mug", robot="so100", source="teleop", fps=FPS,
        class_names=("grey_mug", "red_block"), action_layout=("x", "y", "z", "gripper"),
        joint_names=("j1", "j2", "j3", "j4", "j5"), object_names=("grey_mug", "red_block"),
        prompt_box=(0.0, 0.5, 0.5, 0.2, 0.3, 1.0), seed=7, placement=3,
    )
    fields.update(overrides)
    return EpisodeMeta(**fields)  # type: ignore[arg-type]


def make_cameras() -> dict[str, CameraInfo]:
    k = np.array([[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]])
    return {"front": CameraInfo("front", 64, 48, k), "wrist": CameraInfo("wrist", 80, 60, 2 * k)}


def gradient(cam: CameraInfo, t: int) -> np.ndarray:
    """A smooth RGB image (JPEG reproduces it closely), different per step and channel."""
    y, x = np.mgrid[0:cam.height, 0:cam.width]
    img = np.stack([x * 200 / cam.width + 2 * t, y * 200 / cam.height + 3 * t,
                    np.full_like(x, 40 + 10 * t, dtype=float)], axis=-1)
    return img.astype(np.uint8)


def make_step(t: int, cams: dict[str, CameraInfo]) -> dict[str, object]:
    extr = np.eye(4)
    extr[:3, 3] = (0.1 * t, 0.2, 0.5)
    quat = np.array([np.cos(0.1 * t), 0.0, 0.0, np.sin(0.1 * t)])
    return dict(
        images={name: gradient(cam, t) for name, cam in cams.items()},
        extrinsics={name: extr for name in cams},
        qpos=np.linspace(-1.0, 1.0, 5) + 0.01 * t,
        ee_pose=np.concatenate([[0.3, 0.0, 0.1 + 0.01 * t], quat]),
        gripper=min(1.0, 0.2 * t),
        grasp_box=np.array([0.0, 0.5, 0.4, 0.1, 0.2, 0.9]),
        object_boxes=np.array([[0.0, 0.5, 0.4, 0.1, 0.2, 0.9], schema.NO_BOX]),
        object_poses=np.array([[0.3, 0.0, 0.05, 1, 0, 0, 0], [0.4, 0.1, 0.05, 1, 0, 0, 0]]),
        action=np.array([0.3, 0.0, 0.1, float(t % 2)]),
        timestamp=t / FPS,
    )


def write_episode(out_dir: Path, task: str = "pick_cup", success: bool = True,
                  n_steps: int = N_STEPS) -> Path:
    cams = make_cameras()
    with EpisodeWriter(out_dir, make_meta(task), cams) as writer:
        for t in range(n_steps):
            writer.add_step(**make_step(t, cams))  # type: ignore[arg-type]
        return writer.save(success, {"grasp_attempts": 2, "grasp_successes": 1})


def test_round_trip(tmp_path: Path) -> None:
    cams = make_cameras()
    path = write_episode(tmp_path / "new_dir")
    assert re.fullmatch(r"pick_cup_\d{8}T\d{6}_[0-9a-f]{6}\.hdf5", path.name)
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]

    with open_episode(path) as ep:
        assert len(ep) == N_STEPS
        assert ep.meta.episode_meta() == make_meta()
        assert ep.meta.success is True
        assert ep.meta.extras == {"grasp_attempts": 2, "grasp_successes": 1}
        assert datetime.fromisoformat(ep.meta.created).utcoffset().total_seconds() == 0
        assert ep.cameras == cams
        assert ep.camera_names == ("front", "wrist")
        steps = [make_step(t, cams) for t in range(N_STEPS)]
        fields = {schema.QPOS: "qpos", schema.EE_POSE: "ee_pose", schema.GRASP_BOX: "grasp_box",
                  schema.OBJECT_BOXES: "object_boxes", schema.OBJECT_POSES: "object_poses",
                  schema.ACTION: "action", schema.TIMESTAMPS: "timestamp"}
        for name, key in fields.items():
            got = ep.array(name)
            assert got.dtype == np.float64
            np.testing.assert_array_equal(got, np.array([s[key] for s in steps]))
        np.testing.assert_array_equal(ep.array(schema.GRIPPER)[:, 0],
                                      [s["gripper"] for s in steps])
        for name, cam in cams.items():
            np.testing.assert_array_equal(ep.intrinsics(name), cam.intrinsics)
            np.testing.assert_array_equal(ep.extrinsics(name),
                                          [s["extrinsics"][name] for s in steps])  # type: ignore
            frames = list(ep.images(name))
            assert len(frames) == N_STEPS
            for t, frame in enumerate(frames):
                assert frame.dtype == np.uint8 and frame.shape == (cam.height, cam.width, 3)
                diff = np.abs(frame.astype(float) - gradient(cam, t).astype(float))
                assert diff.mean() < 3.0  # channels not swapped, JPEG loss only
            np.testing.assert_array_equal(ep.image(name, 2), frames[2])
        assert ep.has(schema.QPOS) and not ep.has(schema.GRASP_BOX_PRED)
        with pytest.raises(EpisodeError, match="missing dataset 'observations/grasp_box_pred'"):
            ep.array(schema.GRASP_BOX_PRED)
        with pytest.raises(EpisodeError, match="unknown camera 'side'"):
            ep.image("side", 0)
    assert check_episode(path) == []


def test_file_layout_attrs(tmp_path: Path) -> None:
    path = write_episode(tmp_path)
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == schema.FORMAT and f.attrs["version"] == schema.VERSION
        assert f.attrs["cameras"] == '["front", "wrist"]'
        ds = f[f"{schema.IMAGES}/front"]
        assert ds.chunks == (1,) and ds.attrs["encoding"] == "jpeg"
        assert (ds.attrs["height"], ds.attrs["width"]) == (48, 64)


def test_two_writers_get_different_files(tmp_path: Path) -> None:
    cams = make_cameras()
    with EpisodeWriter(tmp_path, make_meta(), cams) as a, \
            EpisodeWriter(tmp_path, make_meta(), cams) as b:
        assert a.path != b.path
        assert a.path.name.endswith(schema.FILE_SUFFIX + schema.PARTIAL_SUFFIX)
        for writer in (a, b):
            writer.add_step(**make_step(0, cams))  # type: ignore[arg-type]
        paths = {a.save(True), b.save(False)}
    assert len(paths) == 2 and all(p.exists() for p in paths)


def test_save_never_overwrites(tmp_path: Path) -> None:
    cams = make_cameras()
    writer = EpisodeWriter(tmp_path, make_meta(), cams)
    writer.add_step(**make_step(0, cams))  # type: ignore[arg-type]
    taken = writer.path.with_name(writer.path.name[: -len(schema.PARTIAL_SUFFIX)])
    taken.write_bytes(b"someone else's episode")
    final = writer.save(True)
    assert final != taken and final.exists()
    assert taken.read_bytes() == b"someone else's episode"
    assert not list(tmp_path.glob("*" + schema.PARTIAL_SUFFIX))
    assert check_episode(final) == []


def test_publish_without_hard_links(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def no_links(src: object, dst: object) -> None:
        raise OSError(errno.EPERM, "hard links not supported")

    monkeypatch.setattr(os, "link", no_links)
    cams = make_cameras()
    writer = EpisodeWriter(tmp_path, make_meta(), cams)
    writer.add_step(**make_step(0, cams))  # type: ignore[arg-type]
    taken = writer.path.with_name(writer.path.name[: -len(schema.PARTIAL_SUFFIX)])
    taken.write_bytes(b"taken")
    final = writer.save(True)
    assert final != taken and taken.read_bytes() == b"taken"
    assert sorted(tmp_path.iterdir()) == sorted([taken, final])
    assert check_episode(final) == []


def test_discard_leaves_nothing(tmp_path: Path) -> None:
    cams = make_cameras()
    writer = EpisodeWriter(tmp_path, make_meta(), cams)
    writer.add_step(**make_step(0, cams))  # type: ignore[arg-type]
    writer.discard()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(EpisodeError, match="cannot add_step: the writer is discarded"):
        writer.add_step(**make_step(1, cams))  # type: ignore[arg-type]
    with pytest.raises(EpisodeError, match="cannot save"):
        writer.save(True)
    writer.discard()  # idempotent


def test_exception_in_with_leaves_nothing(tmp_path: Path) -> None:
    cams = make_cameras()
    with pytest.raises(RuntimeError, match="operator abort"):
        with EpisodeWriter(tmp_path, make_meta(), cams) as writer:
            writer.add_step(**make_step(0, cams))  # type: ignore[arg-type]
            raise RuntimeError("operator abort")
    assert list(tmp_path.iterdir()) == []


def test_add_step_after_save_raises(tmp_path: Path) -> None:
    cams = make_cameras()
    writer = EpisodeWriter(tmp_path, make_meta(), cams)
    writer.add_step(**make_step(0, cams))  # type: ignore[arg-type]
    final = writer.save(True)
    with pytest.raises(EpisodeError, match="cannot add_step: the writer is saved"):
        writer.add_step(**make_step(1, cams))  # type: ignore[arg-type]
    writer.discard()  # no-op: a saved episode is never deleted
    assert final.exists() and writer.path == final


def test_save_with_zero_steps_raises(tmp_path: Path) -> None:
    with pytest.raises(EpisodeError, match="zero steps"):
        with EpisodeWriter(tmp_path, make_meta(), make_cameras()) as writer:
            writer.save(True)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("field", "value", "match"), [
    ("qpos", np.zeros(4), r"observations/qpos has shape \(4,\), expected \(5,\)"),
    ("qpos", np.array([0.0, np.nan, 0, 0, 0]), "observations/qpos has non-finite"),
    ("ee_pose", np.array([0, 0, 0, 2.0, 0, 0, 0]), "ee_pose: quaternion norm"),
    ("gripper", 1.5, r"gripper: opening outside \[0, 1\]"),
    ("grasp_box", np.array([0.0, 1.2, 0.5, 0.1, 0.1, 1.0]), r"grasp_box: cx outside \[0, 1\]"),
    ("grasp_box", np.array([5.0, 0.5, 0.5, 0.1, 0.1, 1.0]), "grasp_box: class_id"),
    ("timestamp", -1.0, "timestamp -1.0 is before"),
    ("images", {"front": np.zeros((48, 64, 3), np.uint8)}, "images has cameras"),
    ("images", {"front": np.zeros((48, 64, 3), np.float32),
                "wrist": np.zeros((60, 80, 3), np.uint8)}, r"images\['front'\] is float32"),
])
def test_add_step_rejects_bad_values(tmp_path: Path, field: str, value: object,
                                     match: str) -> None:
    cams = make_cameras()
    with EpisodeWriter(tmp_path, make_meta(), cams) as writer:
        writer.add_step(**make_step(0, cams))  # type: ignore[arg-type]
        step = make_step(1, cams)
        step[field] = value
        with pytest.raises(EpisodeError, match=match):
            writer.add_step(**step)  # type: ignore[arg-type]
        assert len(writer) == 1  # nothing of the rejected step was written
        writer.add_step(**make_step(1, cams))  # type: ignore[arg-type]
        path = writer.save(True)
    assert check_episode(path) == []


@pytest.mark.parametrize(("overrides", "match"), [
    ({"source": "simulation"}, "source"),
    ({"fps": 0}, "fps"),
    ({"prompt_box": (0.0, 0.5, 0.5, 0.1, 0.1)}, "prompt_box"),
    ({"seed": True}, "seed"),
    ({"joint_names": ("j1", "j1")}, "joint_names has duplicate"),
    ({"class_names": ()}, "class_names must not be empty"),
])
def test_meta_validation_names_field(overrides: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        make_meta(**overrides)


def test_reader_missing_file(tmp_path: Path) -> None:
    with pytest.raises(EpisodeError, match="no such file") as info:
        EpisodeReader(tmp_path / "nope.hdf5")
    assert info.value.path == tmp_path / "nope.hdf5"


def test_partial_file_not_counted(tmp_path: Path) -> None:
    cams = make_cameras()
    write_episode(tmp_path)
    with EpisodeWriter(tmp_path / "sub", make_meta(), cams) as writer:
        writer.add_step(**make_step(0, cams))  # type: ignore[arg-type]
        report = check_dataset(tmp_path)
        assert report.ok and len(report.good) == 1 and report.partial == [writer.path]
        assert dataset_info(tmp_path)["episodes"] == 1
        writer.discard()


def test_dataset_info(tmp_path: Path) -> None:
    write_episode(tmp_path, "pick_cup", success=True)
    write_episode(tmp_path / "b", "pick_block", success=False, n_steps=3)
    info = dataset_info(tmp_path)
    assert info["episodes"] == 2 and info["frames"] == 8
    assert info["tasks"] == {"pick_block": 1, "pick_cup": 1}
    assert info["targets"] == {"grey_mug": 2} and info["sources"] == {"teleop": 2}
    assert info["success_rate"] == 0.5
    assert info["duration_s"] == pytest.approx(8 / FPS)
    assert info["unreadable"] == [] and info["partial"] == 0


def test_live_predictions_round_trip(tmp_path: Path) -> None:
    cams = make_cameras()
    writer = EpisodeWriter(tmp_path, make_meta(), cams, predictions=True)
    boxes = [np.array([1, 0.5, 0.5, 0.1, 0.2, 0.9]), np.array(schema.NO_BOX)]
    for t, box in enumerate(boxes):
        writer.add_step(**make_step(t, cams), grasp_box_pred=box)
    with pytest.raises(EpisodeError, match="grasp_box_pred"):
        writer.add_step(**make_step(2, cams))  # a prediction is required on every step
    path = writer.save(success=True)
    with EpisodeReader(path) as r:
        np.testing.assert_array_equal(r.array(schema.GRASP_BOX_PRED), np.stack(boxes))
    assert check_episode(path) == []
    plain = EpisodeWriter(tmp_path, make_meta(), cams)
    with pytest.raises(EpisodeError, match="grasp_box_pred"):
        plain.add_step(**make_step(0, cams), grasp_box_pred=boxes[0])
    plain.discard()


def test_an_oriented_live_detectors_boxes_round_trip_and_are_checked(tmp_path: Path) -> None:
    cams = make_cameras()
    writer = EpisodeWriter(tmp_path, make_meta(), cams, predictions=True,
                           obb_predictions=True)
    obbs = [np.array([1, 0.5, 0.5, 0.3, 0.1, 1.0, 0.9]), np.array(schema.NO_OBB)]
    boxes = [np.array([1, 0.5, 0.5, 0.2, 0.3, 0.9]), np.array(schema.NO_BOX)]
    for t, (box, obb) in enumerate(zip(boxes, obbs)):
        writer.add_step(**make_step(t, cams), grasp_box_pred=box, grasp_obb_pred=obb)
    with pytest.raises(EpisodeError, match="grasp_obb_pred"):  # required on every step
        writer.add_step(**make_step(2, cams), grasp_box_pred=boxes[0])
    with pytest.raises(EpisodeError, match=r"grasp_obb_pred: obb h > w"):  # w is the long side
        writer.add_step(**make_step(2, cams), grasp_box_pred=boxes[0],
                        grasp_obb_pred=np.array([1, 0.5, 0.5, 0.1, 0.3, 1.0, 0.9]))
    path = writer.save(success=True)
    with EpisodeReader(path) as r:
        np.testing.assert_array_equal(r.array(schema.GRASP_OBB_PRED), np.stack(obbs))
    assert check_episode(path) == []
    with pytest.raises(ConfigError, match="obb_predictions needs predictions"):
        EpisodeWriter(tmp_path, make_meta(), cams, obb_predictions=True)
