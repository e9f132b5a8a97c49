"""Crafted episode files, made the way an attacker would: a real episode from the writer,
then one dataset replaced (with h5py, or a few bytes patched) by something that lies about
its size. `robograsp dataset check`, the reader, the trainer's dataset and the replay refuse
each with a reason that names the file, never crash, never allocate more than ~256 MB."""

from __future__ import annotations

import os
import resource
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from collections.abc import Callable
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

from robograsp.data import schema
from robograsp.data.image_guard import MAX_DECODED_BYTES, decode_jpeg, read_jpeg_header
from robograsp.data.reader import EpisodeReader
from robograsp.errors import EpisodeError, FrameError
from tests.data.test_check import write_episode

MEMORY_BUDGET = 256 * 2**20  # [bytes] above a check of good files only
FRONT = f"{schema.IMAGES}/front"


def _segment(marker: int, payload: bytes) -> bytes:
    return b"\xff" + bytes([marker]) + struct.pack(">H", len(payload) + 2) + payload


def lying_jpeg(width: int, height: int) -> bytes:
    """A ~200-byte greyscale baseline JPEG whose frame header claims width x height: one
    quantisation table, one-symbol Huffman tables and a scan of zero bits. At 16x16 it
    decodes (see test_crafted_jpeg_is_a_real_jpeg); libjpeg believes whatever SOF says."""
    return (b"\xff\xd8"
            + _segment(0xDB, b"\x00" + bytes([1] * 64))
            + _segment(0xC0, b"\x08" + struct.pack(">HH", height, width) + b"\x01\x01\x11\x00")
            + _segment(0xC4, b"\x00" + bytes([1] + [0] * 15) + b"\x00")  # DC: one code
            + _segment(0xC4, b"\x10" + bytes([1] + [0] * 15) + b"\x00")  # AC: EOB only
            + _segment(0xDA, b"\x01\x01\x00\x00\x3f\x00")
            + b"\x00" * 64 + b"\xff\xd9")


def _set_frame(data: bytes, t: int = 1) -> Callable[[h5py.File, Path], None]:
    def fn(f: h5py.File, _: Path) -> None:
        f[FRONT][t] = np.frombuffer(data, np.uint8)
    return fn


def _declare_huge(f: h5py.File, _: Path) -> None:
    # The episode itself declares the huge size, and the frame agrees with it.
    f[FRONT].attrs["width"] = f[FRONT].attrs["height"] = 20000
    f[FRONT][1] = np.frombuffer(lying_jpeg(20000, 20000), np.uint8)


def _sparse_timestamps(f: h5py.File, _: Path) -> None:
    del f[schema.TIMESTAMPS]  # 2^40 float64, no chunk ever written: a few KB on disk
    f.create_dataset(schema.TIMESTAMPS, shape=(2**40,), dtype="f8", chunks=(2**16,))


def _chunk_bomb(f: h5py.File, _: Path) -> None:
    # /action keeps its (4, 2) shape, but its one gzip chunk inflates to 256 MiB.
    del f[schema.ACTION]
    rows = 2**24
    ds = f.create_dataset(schema.ACTION, shape=(4, 2), maxshape=(None, 2), dtype="f8",
                          chunks=(rows, 2), compression="gzip")
    z = zlib.compressobj()
    zeros = bytes(2**20)
    parts = [z.compress(zeros) for _ in range(rows * 2 * 8 // len(zeros))]
    ds.id.write_direct_chunk((0, 0), b"".join(parts) + z.flush())


def _external_link(f: h5py.File, path: Path) -> None:
    other = path.with_name("elsewhere.h5")
    with h5py.File(other, "w") as g:
        g["qpos"] = np.zeros((4, 3))
    del f[schema.QPOS]
    f[schema.QPOS] = h5py.ExternalLink(str(other), "/qpos")


def _external_storage(f: h5py.File, path: Path) -> None:
    secret = path.with_name("secret.bin")  # e.g. a key the dataset would expose as actions
    secret.write_bytes(os.urandom(64))
    del f[schema.ACTION]
    f.create_dataset(schema.ACTION, shape=(4, 2), dtype="f8", external=[(str(secret), 0, 64)])


def _png_frame(f: h5py.File, _: Path) -> None:
    _, png = cv2.imencode(".png", np.zeros((24, 32, 3), np.uint8))
    f[FRONT][1] = png.reshape(-1)  # cv2.imdecode would happily decode it


def lie_about_frame_length(path: Path, t: int = 1, length: int = 4_000_000_000) -> None:
    """Patch the 4-byte length of frame t's HDF5 descriptor: HDF5 allocates and zeroes
    `length` bytes before it notices the heap object behind it is 768 bytes long."""
    with h5py.File(path, "r") as f:
        offset = f[FRONT].id.get_chunk_info_by_coord((t,)).byte_offset
    with open(path, "r+b") as fh:
        fh.seek(offset)
        fh.write(struct.pack("<I", length))


# name -> (how the episode is damaged, a fragment of the reason reported; "|" separates
# alternatives)
HOSTILE: dict[str, tuple[Callable[[Path], None], str]] = {}


def _h5(fn: Callable[[h5py.File, Path], None]) -> Callable[[Path], None]:
    def apply(path: Path) -> None:
        with h5py.File(path, "r+") as f:
            fn(f, path)
    return apply


HOSTILE.update({
    "jpeg_40000": (_h5(_set_frame(lying_jpeg(40000, 40000))),
                   f"{FRONT}: frame 1: JPEG header says 40000x40000, but 32x24 is declared"),
    "jpeg_20000": (_h5(_set_frame(lying_jpeg(20000, 20000))),
                   "JPEG header says 20000x20000, but 32x24 is declared"),
    "declared_20000": (_h5(_declare_huge), "declared size 20000x20000 would decode to"),
    "sparse_timestamps": (_h5(_sparse_timestamps),
                          "timestamps: shape (1099511627776,) would need 8.0 TiB"),
    "chunk_bomb": (_h5(_chunk_bomb), "'action' has chunks of 256.0 MiB"),
    "frame_length": (lie_about_frame_length,
                     f"{FRONT}: frame 1 is 4000000000 bytes, over the 16 MiB frame limit"),
    "external_link": (_h5(_external_link), "'observations/qpos' is a ExternalLink"),
    "external_storage": (_h5(_external_storage), "'action' keeps its data in external files"),
    "png_frame": (_h5(_png_frame),  # the checker's own SOI/EOI test sees it first
                  f"{FRONT}: frame 1: not a JPEG|{FRONT}: frame 1 is not a complete JPEG"),
})


def _says(text: str, kind: str) -> bool:
    return any(alternative in text for alternative in HOSTILE[kind][1].split("|"))


def hostile_episode(folder: Path, kind: str) -> Path:
    path = write_episode(folder)
    HOSTILE[kind][0](path)
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict[str, Path]]:
    """(a folder with one good episode, a folder with it and every hostile one, name ->
    hostile file)."""
    good_dir = tmp_path_factory.mktemp("good")
    write_episode(good_dir)
    mixed = tmp_path_factory.mktemp("mixed")
    good = write_episode(mixed / "good")
    bad = {kind: hostile_episode(mixed / kind, kind) for kind in HOSTILE}
    return good_dir, good, bad


def run_check(folder: Path) -> tuple[int, str, str, int]:
    """`robograsp dataset check folder` as a subprocess: (exit code, stdout, stderr, peak
    RSS [bytes]); wait4 reports the peak of that one child."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen([sys.executable, "-m", "robograsp.cli", "dataset", "check",
                                 str(folder)], stdout=out, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return proc.returncode, out.read().decode(), err.read().decode(), usage.ru_maxrss * 1024


def test_dataset_check_names_every_hostile_file_in_bounded_memory(files) -> None:  # type: ignore[no-untyped-def]
    good_dir, good, bad = files
    rc0, out0, err0, rss_good = run_check(good_dir)
    assert rc0 == 0 and "1 good, 0 bad" in out0, out0 + err0

    rc, out, err, rss = run_check(good.parent.parent)

    assert rc == 1, out + err
    assert "Traceback" not in err, err
    assert f"1 good, {len(bad)} bad, 0 incomplete" in out, out
    lines = out.splitlines()
    for kind, path in bad.items():
        reasons = [line for line in lines if line.startswith(f"BAD {path}: ")]
        assert any(_says(line, kind) for line in reasons), (kind, reasons)
    assert not any(str(good) in line for line in lines if line.startswith("BAD"))
    grown = rss - rss_good
    print(f"dataset check: peak RSS {rss / 2**20:.0f} MiB, good files only "
          f"{rss_good / 2**20:.0f} MiB (+{grown / 2**20:.0f} MiB)")
    assert grown < MEMORY_BUDGET, f"+{grown / 2**20:.0f} MiB over a check of good files"


def _peak_rss() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _read_everything(path: Path) -> None:
    """What the trainer, the replay and the exporter do with an episode."""
    with EpisodeReader(path) as r:
        len(r)
        for name in schema.STEP_ARRAYS:
            r.array(name)
        for camera in r.camera_names:
            r.extrinsics(camera)
            for _ in r.images(camera):
                pass


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_reader_raises_the_named_error(files, kind: str) -> None:  # type: ignore[no-untyped-def]
    _, good, bad = files
    _read_everything(good)
    before = _peak_rss()
    with pytest.raises(EpisodeError) as caught:  # not cv2.error, MemoryError, OSError
        _read_everything(bad[kind])
    assert str(caught.value).startswith(f"{bad[kind]}: ")
    assert _says(str(caught.value), kind)
    if kind.startswith(("jpeg", "declared", "png")):
        assert isinstance(caught.value.__cause__, FrameError)
    assert _peak_rss() - before < MEMORY_BUDGET


def test_trainer_dataset_raises_the_named_error(files) -> None:  # type: ignore[no-untyped-def]
    from robograsp.policies.config import PolicyConfig
    from robograsp.policies.dataset import PolicyDataset

    _, good, bad = files
    cfg = PolicyConfig(cameras=("front",))
    assert len(PolicyDataset([good], cfg, progress=False)) == 4  # the good file trains
    before = _peak_rss()
    for kind in ("jpeg_20000", "jpeg_40000", "frame_length", "sparse_timestamps"):
        with pytest.raises(EpisodeError, match="header says|bytes, over|would need"):
            PolicyDataset([good, bad[kind]], cfg, progress=False)
    assert _peak_rss() - before < MEMORY_BUDGET


def test_replay_reports_the_reason_and_stops(files) -> None:  # type: ignore[no-untyped-def]
    from robograsp.hardware.sim_arm import SimArmConfig, build_twin
    from robograsp.sim.robot_spec import load_robot_spec
    from teleop_app.dashboard.replay import EpisodePlayer

    _, _, bad = files
    twin = build_twin(load_robot_spec("rg6"), SimArmConfig("pick_big"))
    shown: list[int] = []
    player = EpisodePlayer(bad["jpeg_20000"], twin, lambda images, data, t, n: shown.append(t))
    before = _peak_rss()
    player.start()
    deadline = time.monotonic() + 30.0
    while player.playing and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not player.playing
    assert shown == [0]  # frame 0 is good; frame 1 stops the replay with its reason
    assert player.error is not None and "JPEG header says 20000x20000" in player.error
    assert _peak_rss() - before < MEMORY_BUDGET


@pytest.mark.parametrize("progressive", [False, True])
@pytest.mark.parametrize("size", [(32, 24), (640, 480), (17, 5)])
def test_header_size_matches_what_opencv_decodes(size: tuple[int, int],
                                                 progressive: bool) -> None:
    w, h = size
    rgb = np.random.default_rng(0).integers(0, 256, (h, w, 3), np.uint8)
    _, buf = cv2.imencode(".jpg", rgb, [cv2.IMWRITE_JPEG_PROGRESSIVE, int(progressive)])
    header = read_jpeg_header(buf.tobytes())
    assert (header.width, header.height, header.components) == (w, h, 3)
    assert decode_jpeg(buf.tobytes(), w, h).shape == (h, w, 3)
    with pytest.raises(FrameError, match=f"header says {w}x{h}, but {w + 1}x{h} is declared"):
        decode_jpeg(buf.tobytes(), w + 1, h)


def test_crafted_jpeg_is_a_real_jpeg() -> None:
    # The attack files are not strawmen: at a small size OpenCV decodes the same bytes.
    small = lying_jpeg(16, 16)
    assert cv2.imdecode(np.frombuffer(small, np.uint8), cv2.IMREAD_COLOR).shape == (16, 16, 3)
    assert decode_jpeg(small, 16, 16).shape == (16, 16, 3)
    huge = lying_jpeg(5000, 5000)  # agrees with what is declared, but over the decode limit
    assert 5000 * 5000 * 3 > MAX_DECODED_BYTES
    with pytest.raises(FrameError, match="over the 64 MiB limit"):
        decode_jpeg(huge, 5000, 5000)
    for data, reason in ((b"", "0 bytes"), (b"\x89PNG\r\n", "not a JPEG"),
                         (b"\xff\xd8\xff\xda\x00\x02", "without a frame header"),
                         (b"\xff\xd8\xff\xe0\x40\x00abc", "runs past the end"),
                         # 16 MiB of tiny segments or fill bytes: refused after a bounded walk
                         (b"\xff\xd8" + b"\xff\xe0\x00\x02" * (2**22 - 1), "first 256 segments"),
                         (b"\xff\xd8" + b"\xff" * (2**24 - 2), "over 16 fill bytes")):
        with pytest.raises(FrameError, match=reason):
            decode_jpeg(data, 16, 16)
