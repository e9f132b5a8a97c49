"""A disk that fills up mid-episode: recording stops with a visible error, the session goes
on (and records again once there is room), episodes saved before are untouched."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from robograsp.data import schema
from robograsp.data.check import check_dataset
from tests.reliability.apps import AppProcess
from tests.required import missing

DISK = "400k"  # the tmpfs; the first episode is ~60 KB, the second fills the rest


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 400 KiB tmpfs (needs root / CAP_SYS_ADMIN: skipped without, a failure in CI)."""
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
        time.sleep(1.0)  # the broken file's ids are torn down by now
        s = app.status()
        assert "No space left on device" in s["error"] and not s["recording"], s
        assert s["message"].startswith("error: recording stopped"), s["message"]
        assert not list(out.glob(f"*{schema.PARTIAL_SUFFIX}"))  # its space is given back
        assert app.alive() and s["loop_hz"] > 50
        app.record(frames=3)  # and it records again once there is room
        second = str(app.save()["last_saved"])
        assert sorted(str(p) for p in check_dataset(out).good) == sorted([first, second])
    finally:
        app.kill()
