"""Curation without loss (`robograsp dataset rm | mv | merge | split | relabel`), on real
collected episodes: what is selected moves, nothing else does, trashed episodes leave
training, clashes are refused before anything moves, and a SIGKILL in the middle of an
operation loses no episode (every byte is still under one of the names, and the same
command run again finishes the job)."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from robograsp.cli import main
from robograsp.collect import CollectConfig, collect
from robograsp.data import schema
from robograsp.data.check import check_dataset
from robograsp.data.curate import TMP_MARK, relabel
from robograsp.data.layout import TRASH_DIR, episode_files
from robograsp.data.reader import EpisodeReader
from robograsp.policies.dataset import find_episodes
from robograsp.sim.scene import SceneConfig

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two real PickCup episodes (two targets), small images."""
    out = tmp_path_factory.mktemp("curate") / "recorded"
    result = collect(CollectConfig(task="pick_cup", episodes=2, out=out, seed=5,
                                   scene=SceneConfig(image_width=64, image_height=48)),
                     progress=False)
    return list(result.paths)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _library(recorded: list[Path], folder: Path, n: int) -> dict[str, str]:
    """n real episode files (copies of the recorded ones under their own names): name ->
    sha256."""
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for i in range(n):
        name = f"pick_cup_20261215T12{i // 60:02d}{i % 60:02d}_{i:06x}{schema.FILE_SUFFIX}"
        shutil.copyfile(recorded[i % len(recorded)], folder / name)
        out[name] = _sha(folder / name)
    return out


def _contents(*folders: Path) -> dict[tuple[int, int], str]:
    """sha256 per distinct file (inode) of every episode file in the folders, trash
    included: a file with two names (a move caught half-way) counts once."""
    seen = {}
    for folder in folders:
        if not folder.exists():
            continue
        for p in folder.rglob(f"*{schema.FILE_SUFFIX}"):
            st = p.stat()
            seen[(st.st_dev, st.st_ino)] = _sha(p)
    return seen


def _cli(*args: str) -> int:
    return main(["dataset", *args])


def test_rm_trashes_the_selection_and_training_no_longer_sees_it(
        recorded: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lib = tmp_path / "lib"
    before = _library(recorded, lib, 4)
    failed = sorted(before)[1]
    assert relabel(lib / failed, "failure")
    before[failed] = _sha(lib / failed)
    with EpisodeReader(lib / failed) as r:
        assert r.meta.success is False
    other_target = EpisodeReader(lib / sorted(before)[0]).meta.target

    assert _cli("rm", str(lib), "--outcome", "failure") == 0
    assert (lib / TRASH_DIR / failed).is_file() and not (lib / failed).exists()
    assert _sha(lib / TRASH_DIR / failed) == before[failed]  # the same bytes, set aside
    assert failed not in {p.name for p in find_episodes([lib])}
    assert len(check_dataset(lib, decode_images=False).good) == 3
    # By target: the two episodes of the first target go too; a dry run moves nothing.
    assert _cli("rm", str(lib), "--target", other_target, "--dry-run") == 0
    assert len(episode_files(lib)) == 3
    assert _cli("rm", str(lib), "--target", other_target) == 0
    left = {p.name for p in episode_files(lib)}
    assert all(EpisodeReader(lib / n).meta.target != other_target for n in left), left
    # Restore from the trash: back in training, byte for byte.
    assert _cli("mv", str(lib / TRASH_DIR), str(lib), "--file", failed) == 0
    assert failed in {p.name for p in find_episodes([lib])}
    assert _contents(lib) and sorted(_contents(lib).values()) == sorted(before.values())
    # No selector is refused (rm never trashes everything by accident).
    capsys.readouterr()
    assert _cli("rm", str(lib)) == 2
    assert "--all" in capsys.readouterr().err


def test_mv_and_merge_refuse_name_clashes_before_anything_moves(
        recorded: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    in_a = _library(recorded, a, 3)
    clash = sorted(in_a)[2]
    b.mkdir()
    shutil.copyfile(recorded[0] if _sha(recorded[0]) != in_a[clash] else recorded[1], b / clash)
    in_b = {clash: _sha(b / clash)}
    assert in_b[clash] != in_a[clash]
    capsys.readouterr()
    assert _cli("mv", str(a), str(b), "--all") == 2
    err = capsys.readouterr().err
    assert clash in err and "nothing moved" in err, err
    assert {p.name: _sha(p) for p in episode_files(a)} == in_a  # untouched, both sides
    assert {p.name: _sha(p) for p in episode_files(b)} == in_b

    out = tmp_path / "merged"
    assert _cli("merge", str(a), str(b), "--out", str(out)) == 2
    err = capsys.readouterr().err
    assert clash in err and str(a / clash) in err and str(b / clash) in err, err
    assert not out.exists()
    (b / clash).rename(b / f"renamed_{clash}")
    assert _cli("merge", str(a), str(b), "--out", str(out)) == 0
    merged = {p.name: _sha(p) for p in episode_files(out)}
    assert merged == {**in_a, f"renamed_{clash}": in_b[clash]}
    assert {p.name: _sha(p) for p in episode_files(a)} == in_a  # sources untouched
    assert _cli("merge", str(a), "--out", str(out)) == 2  # never into an existing folder
    # Moving a folder onto itself would unlink the only name of each episode: refused.
    assert _cli("mv", str(a), str(a), "--all") == 2
    assert _cli("mv", str(a), str(a / "."), "--all") == 2
    assert {p.name: _sha(p) for p in episode_files(a)} == in_a


def test_split_by_target_and_into_train_and_val(recorded: list[Path], tmp_path: Path) -> None:
    lib = tmp_path / "lib"
    names = _library(recorded, lib, 6)
    assert _cli("split", str(lib), "--out", str(tmp_path / "by_target"), "--by", "target") == 0
    groups = {p.parent.name: set() for p in episode_files(tmp_path / "by_target")}
    for p in episode_files(tmp_path / "by_target"):
        groups[p.parent.name].add(p.name)
        assert EpisodeReader(p).meta.target == p.parent.name
    assert set().union(*groups.values()) == set(names) and len(groups) == 2
    assert _cli("split", str(lib), "--out", str(tmp_path / "tv"), "--fraction", "0.34") == 0
    train = {p.name for p in episode_files(tmp_path / "tv" / "train")}
    val = {p.name for p in episode_files(tmp_path / "tv" / "val")}
    assert len(val) == 2 and not train & val and train | val == set(names)
    assert {p.name: _sha(p) for p in episode_files(lib)} == names  # the source is as it was


def test_relabel_changes_the_outcome_and_nothing_else(recorded: list[Path],
                                                      tmp_path: Path) -> None:
    lib = tmp_path / "lib"
    name = next(iter(_library(recorded, lib, 1)))
    path = lib / name
    with EpisodeReader(path) as r:
        assert r.meta.success is True
        actions, image = r.array(schema.ACTION), r.image("front", 3)
    assert _cli("relabel", str(path), "--outcome", "failure") == 0
    with EpisodeReader(path) as r:
        assert r.meta.success is False
        np.testing.assert_array_equal(r.array(schema.ACTION), actions)
        np.testing.assert_array_equal(r.image("front", 3), image)
    assert not list(lib.glob(f"*{TMP_MARK}"))
    assert relabel(path, "failure") is False  # already so: not rewritten


def test_a_move_across_filesystems_copies_then_removes(recorded: list[Path],
                                                       tmp_path: Path) -> None:
    shm = Path("/dev/shm")
    if not shm.is_dir() or shm.stat().st_dev == tmp_path.stat().st_dev:
        pytest.skip("no second filesystem (/dev/shm) to move across")
    lib = tmp_path / "lib"
    names = _library(recorded, lib, 2)
    with tempfile.TemporaryDirectory(dir=shm) as other:
        assert _cli("mv", str(lib), other, "--all") == 0
        assert {p.name: _sha(p) for p in episode_files(Path(other))} == names
        assert not episode_files(lib) and not list(Path(other).glob(f"*{TMP_MARK}"))


def _kill_when(proc: subprocess.Popen[bytes], ready, timeout: float = 60.0) -> bool:  # type: ignore[no-untyped-def]
    """SIGKILL proc as soon as ready() holds; False if it finished first."""
    deadline = time.monotonic() + timeout
    while proc.poll() is None:
        if ready():
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            return True
        assert time.monotonic() < deadline, "the command neither progressed nor finished"
        time.sleep(0.0005)
    return False


@pytest.mark.parametrize("operation", ["rm", "merge"])
def test_a_kill_in_the_middle_loses_no_episode_and_a_rerun_finishes(
        recorded: list[Path], tmp_path: Path, operation: str) -> None:
    lib = tmp_path / "lib"
    before = _library(recorded, lib, 100)
    out = tmp_path / "merged"
    if operation == "rm":
        args = ["rm", str(lib), "--all"]
        trash = lib / TRASH_DIR

        def ready() -> bool:
            return trash.is_dir() and any(trash.iterdir())
    else:
        args = ["merge", str(lib), "--out", str(out)]
        partial = tmp_path / ".merged.curate-partial"

        def ready() -> bool:
            return partial.is_dir() and any(partial.iterdir())
    proc = subprocess.Popen([sys.executable, "-m", "robograsp.cli", "dataset", *args],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert _kill_when(proc, ready), "the operation finished before the kill could land"
    # Every episode is still there, whole, under one name or another.
    assert sorted(_contents(lib).values()) == sorted(before.values())
    if operation == "rm":
        assert 0 < len(list((lib / TRASH_DIR).iterdir())) < len(before)
    else:
        assert not out.exists(), "a half merge was published"
    assert _cli(*args) == 0
    if operation == "rm":
        assert not episode_files(lib)
        assert sorted(_sha(p) for p in (lib / TRASH_DIR).iterdir()) == sorted(before.values())
        assert {p.name for p in (lib / TRASH_DIR).iterdir()} == set(before)
    else:
        assert {p.name: _sha(p) for p in episode_files(out)} == before
        assert not (tmp_path / ".merged.curate-partial").exists()
    assert {p.name: _sha(p) for p in episode_files(lib)} == (before if operation == "merge"
                                                              else {})
