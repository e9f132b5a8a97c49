"""Dataset export (robograsp/data/export): real twin episodes -> LeRobot v3 and robomimic,
read back with pyarrow, PyAV and h5py only (no lerobot, no robomimic)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import av
import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from robograsp.cli import main
from robograsp.collect import CollectConfig, collect
from robograsp.data import schema
from robograsp.data.export import (
    LeRobotExportConfig,
    export_lerobot,
)
from robograsp.data.export import video as video_mod
from robograsp.data.export.robomimic import split
from robograsp.data.reader import EpisodeReader
from robograsp.errors import ConfigError, EpisodeError
from robograsp.sim.scene import SceneConfig

W, H = 128, 96


@pytest.fixture(scope="module")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export") / "episodes"
    collect(CollectConfig(task="pick_big", episodes=3, out=out, seed=3,
                          scene=SceneConfig(image_width=W, image_height=H)), progress=False)
    return out


@pytest.fixture(scope="module")
def lerobot(episodes: Path) -> Path:
    out = episodes.parent / "lerobot"
    export_lerobot(LeRobotExportConfig(root=episodes, out=out, repo_id="lab/pick_big"))
    return out


def _lengths(episodes: Path) -> list[int]:
    lengths = []
    for p in sorted(episodes.glob("*.hdf5")):
        with EpisodeReader(p) as ep:
            lengths.append(len(ep))
    return lengths


def _decode(path: Path) -> tuple[list[np.ndarray], list[float], av.video.stream.VideoStream]:
    with av.open(str(path)) as c:
        stream = c.streams.video[0]
        codec, pix = stream.codec_context.name, stream.pix_fmt
        frames, times = [], []
        for frame in c.decode(stream):
            frames.append(frame.to_ndarray(format="rgb24"))
            times.append(float(frame.time))
    return frames, times, (codec, pix)


def test_lerobot_layout_counts_and_videos(episodes: Path, lerobot: Path) -> None:
    lengths = _lengths(episodes)
    info = json.loads((lerobot / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["total_episodes"] == 3 and info["total_frames"] == sum(lengths)
    assert info["fps"] == 10 and isinstance(info["fps"], int)
    assert info["splits"] == {"train": "0:3"} and info["robot_type"] == "rg6"
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == ("videos/{video_key}/chunk-{chunk_index:03d}/"
                                  "file-{file_index:03d}.mp4")
    feats = info["features"]
    assert feats["action"]["names"] == ["x", "y", "z", "gripper"]
    assert feats["observation.state"]["names"] == ["x", "y", "z", "qw", "qx", "qy", "qz",
                                                   "gripper"]
    assert feats["observation.grasp_box"]["names"] == list(schema.GRASP_BOX_FIELDS)
    assert feats["observation.grasp_box_pred"]["shape"] == [6]

    # the frame table: columns = the non-video features, types as the features say
    data = pq.read_table(lerobot / "data/chunk-000/file-000.parquet")
    non_video = [k for k, f in feats.items() if f["dtype"] != "video"]
    assert data.column_names == non_video
    assert data.num_rows == sum(lengths)
    for key in non_video:
        col = data.column(key).combine_chunks()
        shape = feats[key]["shape"]
        want = {"float32": pa.float32(), "int64": pa.int64()}[feats[key]["dtype"]]
        if shape == [1]:
            assert col.type == want, key
        else:
            assert col.type == pa.list_(want, shape[0]), key
    np.testing.assert_array_equal(data.column("index").to_numpy(), np.arange(sum(lengths)))
    ep_idx = data.column("episode_index").to_numpy()
    np.testing.assert_array_equal(np.bincount(ep_idx), lengths)
    frame_idx = data.column("frame_index").to_numpy()
    np.testing.assert_allclose(data.column("timestamp").to_numpy(), frame_idx / 10.0, atol=1e-6)

    # the first episode's actions survive (float32)
    first = min(episodes.glob("*.hdf5"))
    with EpisodeReader(first) as ep:
        want_action = ep.array(schema.ACTION)
        want_frame = ep.image("front", 0)
    got = np.stack(data.column("action").to_numpy(zero_copy_only=False)[:lengths[0]])
    np.testing.assert_allclose(got, want_action, rtol=1e-6, atol=1e-6)

    # episodes: rows, spans, tasks, success and source
    eps = pq.read_table(lerobot / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["episode_index"] for e in eps] == [0, 1, 2]
    assert [e["length"] for e in eps] == lengths
    assert [e["dataset_to_index"] - e["dataset_from_index"] for e in eps] == lengths
    assert all(e["tasks"] == ["pick_big: pick up the big_block"] for e in eps)
    assert all(e["source"] == "expert" and isinstance(e["success"], bool) for e in eps)
    assert all(e["data/chunk_index"] == 0 and e["data/file_index"] == 0 for e in eps)

    # every camera: one H.264 yuv420p file, all frames, right size, spans per episode
    for cam in ("front", "wrist"):
        key = f"observation.images.{cam}"
        assert feats[key]["dtype"] == "video" and feats[key]["shape"] == [H, W, 3]
        assert feats[key]["info"]["video.codec"] == "h264"
        assert feats[key]["info"]["video.pix_fmt"] == "yuv420p"
        frames, times, (codec, pix) = _decode(lerobot / f"videos/{key}/chunk-000/file-000.mp4")
        assert (codec, pix) == ("h264", "yuv420p")
        assert len(frames) == sum(lengths)
        assert all(f.shape == (H, W, 3) for f in frames)
        np.testing.assert_allclose(times, np.arange(sum(lengths)) / 10.0, atol=1e-3)
        start = 0
        for e, n in zip(eps, lengths):
            assert e[f"videos/{key}/from_timestamp"] == pytest.approx(start / 10.0)
            assert e[f"videos/{key}/to_timestamp"] == pytest.approx((start + n) / 10.0)
            start += n
        if cam == "front":  # lossy, but close to the recorded frame
            assert np.abs(frames[0].astype(float) - want_frame).mean() < 8.0

    # tasks: the task string is the (pandas) index, as LeRobot's DataFrame has it
    tasks = pq.read_table(lerobot / "meta/tasks.parquet")
    assert tasks.column("__index_level_0__").to_pylist() == ["pick_big: pick up the big_block"]
    assert tasks.column("task_index").to_pylist() == [0]
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["__index_level_0__"]
    assert "lab/pick_big" in (lerobot / "README.md").read_text()


def test_lerobot_stats(lerobot: Path) -> None:
    info = json.loads((lerobot / "meta/info.json").read_text())
    st = json.loads((lerobot / "meta/stats.json").read_text())
    assert set(st) == set(info["features"])
    for key, s in st.items():
        assert set(s) >= {"min", "max", "mean", "std", "count", "q01", "q50", "q99"}, key
        for name, v in s.items():
            assert np.all(np.isfinite(np.asarray(v, dtype=float))), (key, name)
        if info["features"][key]["dtype"] == "video":
            assert np.asarray(s["mean"]).shape == (3, 1, 1)
            assert 0.0 <= np.min(s["min"]) and np.max(s["max"]) <= 1.0
        else:
            assert np.asarray(s["mean"]).shape == tuple(info["features"][key]["shape"])
            assert s["count"] == [info["total_frames"]]
            assert np.all(np.asarray(s["min"]) <= np.asarray(s["mean"]))
            assert np.all(np.asarray(s["mean"]) <= np.asarray(s["max"]))


def test_lerobot_fps_subsample_and_av1(episodes: Path, tmp_path: Path) -> None:
    out = tmp_path / "av1"
    result = export_lerobot(LeRobotExportConfig(root=episodes, out=out, codec="av1", fps=5))
    lengths = [(n + 1) // 2 for n in _lengths(episodes)]
    assert result.frames == sum(lengths)
    info = json.loads((out / "meta/info.json").read_text())
    assert info["fps"] == 5
    frames, _, (codec, pix) = _decode(
        out / "videos/observation.images.wrist/chunk-000/file-000.mp4")
    assert len(frames) == sum(lengths) and pix == "yuv420p" and "av1" in codec
    with pytest.raises(ConfigError, match="must divide"):
        export_lerobot(LeRobotExportConfig(root=episodes, out=tmp_path / "x", fps=3))


def test_lerobot_av1_episodes_shorter_than_the_encoder_lookahead(
        episodes: Path, tmp_path: Path) -> None:
    """At 1 fps an episode is a handful of frames, fewer than SVT-AV1 holds back before its
    first packet, so no video file exists yet when the next episode is added (CI once failed
    on this at 5 fps, depending on the encoder's threads)."""
    out = tmp_path / "av1_1fps"
    result = export_lerobot(LeRobotExportConfig(root=episodes, out=out, codec="av1", fps=1))
    lengths = [(n + 9) // 10 for n in _lengths(episodes)]
    assert result.frames == sum(lengths) and max(lengths) < 16
    for camera in ("front", "wrist"):
        frames, _, _ = _decode(out / f"videos/observation.images.{camera}/chunk-000/file-000.mp4")
        assert len(frames) == sum(lengths)


def test_mixed_fps_refused_naming_the_file(episodes: Path, tmp_path: Path) -> None:
    mixed = tmp_path / "mixed"
    shutil.copytree(episodes, mixed)
    odd = max(mixed.glob("*.hdf5"))
    with h5py.File(odd, "r+") as f:
        f.attrs["fps"] = 20.0
    out = tmp_path / "out"
    with pytest.raises(EpisodeError, match="fps") as err:
        export_lerobot(LeRobotExportConfig(root=mixed, out=out))
    assert err.value.path == odd
    assert main(["dataset", "export", str(mixed), "--format", "robomimic",
                 "--out", str(tmp_path / "r.hdf5")]) == 1
    assert not out.exists() and not (tmp_path / "r.hdf5").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mixed"]


def test_existing_out_refused_and_interrupt_leaves_nothing(
        episodes: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not empty"):
        export_lerobot(LeRobotExportConfig(root=episodes, out=out))
    assert main(["dataset", "export", str(episodes), "--format", "lerobot",
                 "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]

    calls = {"n": 0}
    real = video_mod.VideoWriter.write

    def write(self: video_mod.VideoWriter, rgb: np.ndarray) -> None:
        calls["n"] += 1
        if calls["n"] == 60:
            raise KeyboardInterrupt
        real(self, rgb)

    monkeypatch.setattr(video_mod.VideoWriter, "write", write)
    with pytest.raises(KeyboardInterrupt):
        export_lerobot(LeRobotExportConfig(root=episodes, out=tmp_path / "new"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no half dataset, no temp


def test_cli_lerobot_and_option_errors(episodes: Path, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ds"
    out.mkdir()  # an empty folder is fine
    assert main(["dataset", "export", str(episodes), "--format", "lerobot", "--out", str(out),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["episodes"] == 3 and summary["format"] == "lerobot"
    assert (out / "meta/info.json").is_file()
    assert main(["dataset", "export", str(episodes), "--format", "robomimic",
                 "--out", str(tmp_path / "r.hdf5"), "--codec", "av1"]) == 2
    assert "--codec applies to --format lerobot only" in capsys.readouterr().err
    assert main(["dataset", "export", str(episodes), "--format", "lerobot",
                 "--out", str(tmp_path / "y"), "--repo-id", "no slash"]) == 2
    with pytest.raises(SystemExit):
        main(["dataset", "export", str(episodes), "--out", str(tmp_path / "z")])  # no --format


def test_robomimic_layout(episodes: Path, tmp_path: Path) -> None:
    out = tmp_path / "demos.hdf5"
    assert main(["dataset", "export", str(episodes), "--format", "robomimic",
                 "--out", str(out)]) == 0
    lengths = _lengths(episodes)
    paths = sorted(episodes.glob("*.hdf5"))
    with h5py.File(out, "r") as f:
        data = f["data"]
        assert data.attrs["total"] == sum(lengths)
        env = json.loads(data.attrs["env_args"])
        assert env["env_name"] == "robograsp/pick_big" and env["type"] == 2
        assert sorted(data) == ["demo_0", "demo_1", "demo_2"]
        for i, (n, p) in enumerate(zip(lengths, paths)):
            demo = data[f"demo_{i}"]
            assert demo.attrs["num_samples"] == n
            assert demo["actions"].shape == (n, 4)
            obs = demo["obs"]
            assert obs["front_image"].shape == (n, H, W, 3)
            assert obs["front_image"].dtype == np.uint8
            assert obs["wrist_image"].shape == (n, H, W, 3)
            assert obs["ee_pos"].shape == (n, 3) and obs["ee_quat"].shape == (n, 4)
            assert obs["gripper"].shape == (n, 1) and obs["grasp_box"].shape == (n, 6)
            with EpisodeReader(p) as ep:
                pose = ep.array(schema.EE_POSE)
                np.testing.assert_array_equal(demo["actions"][()], ep.array(schema.ACTION))
                np.testing.assert_array_equal(obs["front_image"][3], ep.image("front", 3))
                success = ep.meta.success
            np.testing.assert_array_equal(obs["ee_quat"][()], pose[:, [4, 5, 6, 3]])  # xyzw
            rewards, dones = demo["rewards"][()], demo["dones"][()]
            assert rewards.shape == dones.shape == (n,)
            assert rewards.sum() == float(success) and rewards[-1] == float(success)
            assert dones[-1] == 1 and dones.sum() == 1
        train = [s.decode() for s in f["mask/train"][()]]
        valid = [s.decode() for s in f["mask/valid"][()]]
        assert len(valid) == 1 and sorted(train + valid) == ["demo_0", "demo_1", "demo_2"]
    assert main(["dataset", "export", str(episodes), "--format", "robomimic",
                 "--out", str(out)]) == 2  # exists: refused


def test_split_by_episode() -> None:
    assert split(1, 0.1, 0) == ([0], [])
    for n in (2, 3, 10, 25):
        train, valid = split(n, 0.1, 0)
        assert len(valid) == max(1, round(0.1 * n)) and sorted(train + valid) == list(range(n))
