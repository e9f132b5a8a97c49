"""Dataset import (robograsp/data/export/lerobot_import.py): twin episodes -> LeRobot v3 ->
episodes again, checked against the originals, by `dataset check` and by `robograsp train`."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from robograsp.cli import main
from robograsp.collect import CollectConfig, collect
from robograsp.data import schema
from robograsp.data.export import LeRobotExportConfig, export_lerobot
from robograsp.data.export.lerobot_import import (
    LeRobotImportConfig,
    LeRobotImportError,
    import_lerobot,
)
from robograsp.data.export.video import VideoWriter
from robograsp.data.reader import EpisodeReader
from robograsp.sim.scene import SceneConfig

REPO = Path(__file__).resolve().parents[2]
W, H = 128, 96


@pytest.fixture(scope="module")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("import") / "episodes"
    collect(CollectConfig(task="pick_big", episodes=3, out=out, seed=3,
                          scene=SceneConfig(image_width=W, image_height=H)), progress=False)
    return out


@pytest.fixture(scope="module")
def lerobot(episodes: Path) -> Path:
    out = episodes.parent / "lerobot"
    export_lerobot(LeRobotExportConfig(root=episodes, out=out, repo_id="lab/pick_big"))
    return out


@pytest.fixture(scope="module")
def imported(lerobot: Path) -> Path:
    out = lerobot.parent / "imported"
    assert main(["dataset", "import", str(lerobot), "--format", "lerobot",
                 "--out", str(out), "--json"]) == 0
    return out


def test_roundtrip_matches_the_originals(episodes: Path, imported: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    originals = sorted(episodes.glob("*.hdf5"))
    # our export keeps the file names (episode row robograsp/file): matched one to one
    assert sorted(p.name for p in imported.iterdir()) == [p.name for p in originals]
    for path in originals:
        with EpisodeReader(path) as a, EpisodeReader(imported / path.name) as b:
            assert len(a) == len(b) > 0
            for name in (schema.ACTION, schema.EE_POSE, schema.GRIPPER, schema.GRASP_BOX):
                np.testing.assert_allclose(b.array(name), a.array(name), atol=1e-6, err_msg=name)
            np.testing.assert_allclose(b.array(schema.TIMESTAMPS), a.array(schema.TIMESTAMPS),
                                       atol=1e-5)
            assert b.has(schema.GRASP_BOX_PRED) == a.has(schema.GRASP_BOX_PRED)
            for cam in ("front", "wrist"):
                assert (b.cameras[cam].width, b.cameras[cam].height) == (W, H)
                diffs = [np.abs(b.image(cam, t).astype(float) - a.image(cam, t)).mean()
                         for t in range(0, len(a), 5)]
                assert max(diffs) < 8.0, (cam, diffs)  # JPEG -> H.264 -> JPEG
            ma, mb = a.meta, b.meta
            assert (mb.task, mb.target, mb.success, mb.source, mb.robot, mb.fps) == (
                ma.task, ma.target, ma.success, ma.source, ma.robot, ma.fps)
            assert mb.class_names == ma.class_names
            assert mb.action_layout == ma.action_layout
            assert mb.prompt_box == ma.prompt_box
            assert mb.extras["lerobot_task"] == "pick_big: pick up the big_block"
            assert "qpos" in mb.extras["unrecorded"]
    assert main(["dataset", "check", str(imported)]) == 0
    assert "3 good, 0 bad" in capsys.readouterr().out


def test_train_runs_on_the_imported_folder(imported: Path, tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "robograsp.cli", "train", "--policy", "dp", "--data",
         str(imported), "--preset", "quick", "--steps", "1", "--threads", "1",
         "--out", str(tmp_path / "run"), "--json"], check=False, capture_output=True,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1])["steps"] == 1


def _copy(lerobot: Path, to: Path) -> Path:
    shutil.copytree(lerobot, to)
    return to


def _edit_info(root: Path, edit: object) -> None:
    path = root / "meta/info.json"
    info = json.loads(path.read_text())
    edit(info)  # type: ignore[operator]
    path.write_text(json.dumps(info))


def test_an_unknown_feature_is_named_and_skipped(lerobot: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    src = _copy(lerobot, tmp_path / "extra")
    data = src / "data/chunk-000/file-000.parquet"
    table = pq.read_table(data)
    velocity = pa.FixedSizeListArray.from_arrays(
        pa.array(np.zeros(3 * table.num_rows, np.float32)), 3)
    table = table.append_column("observation.velocity", velocity)
    # HF datasets may write variable-length lists instead of fixed-size ones: both read
    i = table.column_names.index("action")
    table = table.set_column(i, "action", table.column("action").cast(pa.list_(pa.float32())))
    pq.write_table(table, data)
    _edit_info(src, lambda i: i["features"].__setitem__(
        "observation.velocity", {"dtype": "float32", "shape": [3], "names": ["vx", "vy", "vz"]}))
    capsys.readouterr()
    result = import_lerobot(LeRobotImportConfig(src=src, out=tmp_path / "out"))
    assert result.skipped == ("observation.velocity",) and result.episodes == 3
    err = capsys.readouterr().err
    assert "skipping feature 'observation.velocity'" in err
    assert len(list((tmp_path / "out").glob("*.hdf5"))) == 3


def test_missing_required_features_fail_naming_them(lerobot: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    src = _copy(lerobot, tmp_path / "no_action")
    _edit_info(src, lambda i: i["features"].pop("action"))
    out = tmp_path / "out"
    assert main(["dataset", "import", str(src), "--format", "lerobot", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert str(src) in err and "'action'" in err
    assert not out.exists()

    no_cam = _copy(lerobot, tmp_path / "no_camera")
    _edit_info(no_cam, lambda i: [i["features"].pop(k) for k in list(i["features"])
                                  if k.startswith("observation.images.")])
    with pytest.raises(LeRobotImportError, match="no camera") as exc:
        import_lerobot(LeRobotImportConfig(src=no_cam, out=out))
    assert exc.value.path == no_cam
    assert sorted(p.name for p in tmp_path.iterdir()) == ["no_action", "no_camera"]


def test_existing_out_refused_and_a_failure_leaves_nothing(
        lerobot: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["dataset", "import", str(lerobot), "--format", "lerobot",
                 "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]

    # a truncated video: the third episode's frames are missing -> error, no partial folder
    src = _copy(lerobot, tmp_path / "short")
    video = src / "videos/observation.images.front/chunk-000/file-000.mp4"
    with av.open(str(video)) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(c.streams.video[0])]
    with VideoWriter(video, 10, W, H) as w:
        for f in frames[:50]:
            w.write(f)
    with pytest.raises(LeRobotImportError, match="observation.images.front"):
        import_lerobot(LeRobotImportConfig(src=src, out=tmp_path / "new"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "short"]
