"""A disk that fills up mid-episode: recording stops with a visible error, the session goes
on (and records again once there is room), episodes saved before are untouched."""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from robograsp.data import schema
from robograsp.data.check import check_dataset
from tests.reliability.apps import AppProcess
from tests.required import missing

# The tmpfs. A 5-frame episode takes ~190 KB (HDF5 allocates whole chunks; measured on
# schema version 2): room for the first, the one that fills the disk, and after that
# failure a short third with margin (400 KiB once left 213 KB free for a ~190 KB episode).
DISK = "640k"


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A small tmpfs (needs root / CAP_SYS_ADMIN: skipped without, a failure in CI)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={DISK}", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        missing(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def _fill_the_disk(app: AppProcess) -> str:
    """Save one short episode, then record until the disk is full; returns the saved path.
    Waits until the recorder reports the error or the app process has died."""
    app.record(frames=5)
    first = str(app.save()["last_saved"])
    app.press(" ")
    deadline = time.monotonic() + 60
    while app.alive() and time.monotonic() < deadline:
        try:
            if app.status()["error"] is not None:
                break
        except OSError:
            break  # the app just died
        time.sleep(0.05)
    return first


def _wait_for_the_space_back(disk: Path, keep: Path, timeout: float = 30.0) -> None:
    """Wait until the broken episode's space is free again: all of the disk but the saved
    episode (and a little for the file system's own use). The writer process lets go of the
    file after the error; on a starved machine that took longer than the 1 s once slept here,
    and the next recording hit a disk still full."""
    def free() -> int:
        st = os.statvfs(disk)
        return st.f_bavail * st.f_frsize

    total = os.statvfs(disk).f_blocks * os.statvfs(disk).f_frsize
    wanted = total - keep.stat().st_size - 32 * 1024
    deadline = time.monotonic() + timeout
    while free() < wanted and time.monotonic() < deadline:
        time.sleep(0.1)
    assert free() >= wanted, (f"the failed episode's space was never given back: "
                              f"{free()} B free of {total} B, {keep.stat().st_size} B saved")


@pytest.mark.slow
def test_a_full_disk_never_damages_saved_episodes(tmp_path: Path, small_disk: Path) -> None:
    out = small_disk / "rec"
    app = AppProcess(tmp_path, out, fps=30.0)
    try:
        first = _fill_the_disk(app)
    finally:
        app.kill()
    report = check_dataset(out)
    assert report.ok and [str(p) for p in report.good] == [first], report.to_json()


@pytest.mark.slow
def test_full_disk_stops_recording_and_the_session_goes_on(tmp_path: Path,
                                                          small_disk: Path) -> None:
    out = small_disk / "rec"
    app = AppProcess(tmp_path, out, fps=30.0)
    try:
        first = _fill_the_disk(app)
        _wait_for_the_space_back(small_disk, keep=Path(first))
        s = app.status()
        assert "No space left on device" in s["error"] and not s["recording"], s
        assert s["message"].startswith("error: recording stopped"), s["message"]
        assert not list(out.glob(f"*{schema.PARTIAL_SUFFIX}"))
        assert app.alive() and s["loop_hz"] > 50
        app.record(frames=3)  # and it records again once there is room
        second = str(app.save()["last_saved"])
        assert sorted(str(p) for p in check_dataset(out).good) == sorted([first, second])
    finally:
        app.kill()
