"""check_episode / check_dataset: every kind of damage is reported, nothing is modified."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest

from robograsp.data import schema
from robograsp.data.check import check_dataset, check_episode, dataset_info
from robograsp.data.meta import CameraInfo, EpisodeMeta
from robograsp.data.writer import EpisodeWriter
from robograsp.errors import ConfigError

N_STEPS = 4


def write_episode(out_dir: Path) -> Path:
    """A small valid episode: one 32x24 camera, 3 joints, 1 object."""
    meta = EpisodeMeta(task="pick_cup", target="grey_mug", robot="so100", source="expert",
                       fps=20.0, class_names=("grey_mug",), action_layout=("x", "gripper"),
                       joint_names=("j1", "j2", "j3"), object_names=("grey_mug",))
    cam = CameraInfo("front", 32, 24, np.diag([30.0, 30.0, 1.0]))
    y, x = np.mgrid[0:24, 0:32]
    with EpisodeWriter(out_dir, meta, {"front": cam}) as writer:
        for t in range(N_STEPS):
            img = np.stack([x * 6, y * 8, np.full_like(x, 10 * t)], axis=-1).astype(np.uint8)
            writer.add_step(images={"front": img}, extrinsics={"front": np.eye(4)},
                            qpos=np.full(3, 0.1 * t), ee_pose=np.array([0, 0, 0, 1, 0, 0, 0.0]),
                            gripper=0.5, grasp_box=np.array([0, 0.5, 0.5, 0.2, 0.2, 1.0]),
                            object_boxes=np.array([[0, 0.5, 0.5, 0.2, 0.2, 1.0]]),
                            object_poses=np.array([[0.3, 0, 0, 1, 0, 0, 0.0]]),
                            action=np.array([0.1 * t, 0.0]), timestamp=t / 20.0)
        return writer.save(True)


def truncate(path: Path) -> None:
    os.truncate(path, path.stat().st_size // 2)


def random_bytes(path: Path) -> None:
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, np.uint8).tobytes())


def edit(fn: Callable[[h5py.File], None]) -> Callable[[Path], None]:
    def apply(path: Path) -> None:
        with h5py.File(path, "r+") as f:
            fn(f)
    return apply


def _set(name: str, index: tuple[int, ...], value: float) -> Callable[[h5py.File], None]:
    def fn(f: h5py.File) -> None:
        data = f[name][()]
        data[index] = value
        f[name][...] = data
    return fn


def _shorten_images(f: h5py.File) -> None:
    f[f"{schema.IMAGES}/front"].resize((N_STEPS - 1,))


def _cut_jpeg(f: h5py.File) -> None:
    ds = f[f"{schema.IMAGES}/front"]
    ds[1] = ds[1][: len(ds[1]) // 2]


DAMAGE: dict[str, tuple[Callable[[Path], None], list[str]]] = {
    "truncated": (truncate, ["not a readable HDF5 file (truncated or corrupt?)"]),
    "random_bytes": (random_bytes, ["not a readable HDF5 file"]),
    "missing_dataset": (edit(lambda f: f.__delitem__(schema.QPOS)),
                        ["missing dataset 'observations/qpos'"]),
    "wrong_version": (edit(lambda f: f.attrs.__setitem__("version", 99)),
                      ["version 99 found", "only versions 1, 2 are supported"]),
    "wrong_format": (edit(lambda f: f.attrs.__setitem__("format", "other")),
                     ["attribute format is 'other'"]),
    "missing_attr": (edit(lambda f: f.attrs.__delitem__("robot")),
                     ["missing required attribute(s): robot"]),
    "wrong_length": (edit(lambda f: f[schema.ACTION].resize(N_STEPS - 1, axis=0)),
                     ["action: shape (3, 2), expected (4, 2)"]),
    "grasp_box_out_of_range": (edit(_set(schema.GRASP_BOX, (2, 1), 1.5)),
                               ["observations/grasp_box: cx outside [0, 1] at step 2"]),
    "bad_class_id": (edit(_set(schema.OBJECT_BOXES, (1, 0, 0), 1.0)),
                     ["observations/object_boxes: class_id is not an integer index"]),
    "nan_qpos": (edit(_set(schema.QPOS, (3, 1), np.nan)),
                 ["observations/qpos: non-finite values (NaN/inf) at step 3"]),
    "gripper_range": (edit(_set(schema.GRIPPER, (0, 0), -0.5)),
                      ["observations/gripper: opening outside [0, 1] at step 0"]),
    "quaternion": (edit(_set(schema.EE_POSE, (1, 3), 0.9)),
                   ["observations/ee_pose: quaternion norm differs"]),
    "timestamps": (edit(_set(schema.TIMESTAMPS, (2,), 0.0)),
                   ["timestamps: decreasing at step 2"]),
    "missing_frame": (edit(_shorten_images), ["observations/images/front: 3 frames, expected 4"]),
    "cut_jpeg": (edit(_cut_jpeg), ["observations/images/front: frame 1 is not a complete JPEG"]),
    "missing_intrinsics": (edit(lambda f: f.__delitem__(f"{schema.INTRINSICS}/front")),
                           ["missing dataset 'observations/camera_intrinsics/front'"]),
}


@pytest.mark.parametrize("kind", sorted(DAMAGE))
def test_damage_is_reported_with_file_and_field(tmp_path: Path, kind: str) -> None:
    damage, expected = DAMAGE[kind]
    path = write_episode(tmp_path)
    assert check_episode(path) == []
    damage(path)
    before = (path.read_bytes(), path.stat().st_mtime_ns)

    problems = check_episode(path)

    assert problems, f"{kind} not detected"
    assert all(p.startswith(f"{path}: ") for p in problems)
    text = "\n".join(problems)
    for fragment in expected:
        assert fragment in text
    assert (path.read_bytes(), path.stat().st_mtime_ns) == before  # checking never writes

    report = check_dataset(tmp_path)
    assert not report.ok and report.bad == {path: problems} and report.good == []
    assert (path.read_bytes(), path.stat().st_mtime_ns) == before


def test_check_dataset_mixed(tmp_path: Path) -> None:
    good = write_episode(tmp_path / "a")
    bad = write_episode(tmp_path / "b" / "c")
    truncate(bad)
    partial = tmp_path / "a" / f"pick_cup_x{schema.FILE_SUFFIX}{schema.PARTIAL_SUFFIX}"
    partial.write_bytes(b"in progress")
    report = check_dataset(tmp_path)
    assert report.good == [good] and list(report.bad) == [bad] and report.partial == [partial]
    summary = json.loads(json.dumps(report.to_json()))
    assert summary["ok"] is False and summary["episodes"] == 2
    assert summary["partial"] == [str(partial)]
    info = dataset_info(tmp_path)
    assert info["episodes"] == 1 and info["frames"] == N_STEPS and info["partial"] == 1
    assert len(info["unreadable"]) == 1 and str(bad) in info["unreadable"][0]  # type: ignore
    assert info["duration_s"] == pytest.approx(N_STEPS / 20.0)


def test_check_without_decoding(tmp_path: Path) -> None:
    path = write_episode(tmp_path)
    edit(_cut_jpeg)(path)
    assert check_episode(path, decode_images=False) == []
    assert check_episode(path) != []


def test_check_dataset_missing_root(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        check_dataset(tmp_path / "nowhere")
    assert dataset_info(tmp_path)["episodes"] == 0
