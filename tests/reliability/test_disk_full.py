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
from teleop_app.app import TeleopApp
from tests.reliability.apps import AppProcess
from tests.teleop_app.conftest import start_app

DISK = "400k"  # the tmpfs; the first episode is ~60 KB, the second fills the rest


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 400 KiB tmpfs (needs root / CAP_SYS_ADMIN; skipped elsewhere)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={DISK}", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def _wait(predicate, timeout: float = 30.0) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # HDF5 ids
def test_full_disk_stops_recording_and_the_session_goes_on(tmp_path: Path,
                                                          small_disk: Path) -> None:
    out = small_disk / "rec"
    app: TeleopApp = start_app(tmp_path, out=out, fps=30.0)
    try:
        app.start_recording()
        _wait(lambda: app.recorder.status().frames >= 5)
        first = app.stop_and_save("success")
        assert first is not None
        app.start_recording()  # this one runs until the disk is full
        _wait(lambda: not app.recorder.recording)
        s = app.status()
        assert not s["recording"] and "No space left on device" in s["error"]
        assert s["message"].startswith("error: recording stopped"), s["message"]
        assert not list(out.glob(f"*{schema.PARTIAL_SUFFIX}"))  # its space is given back
        # The session runs on: control loop, status, and recording once there is room.
        assert app.loop.status().loop_hz > 50 and app.xr_server is not None
        report = check_dataset(out)
        assert report.ok and report.good == [first]
        app.start_recording()
        _wait(lambda: app.recorder.status().frames >= 3)
        second = app.stop_and_save("failure")
        assert second is not None and check_dataset(out).good == sorted([first, second])
    finally:
        app.stop()


@pytest.mark.slow
@pytest.mark.xfail(reason="known gap (docs/reliability.md): after EFBIG, which truncating "
                   "the file does not clear, HDF5 2.0 can crash the app while closing it; "
                   "needs the episode writer in its own process", strict=False)
def test_file_size_limit_in_a_real_app_process(tmp_path: Path) -> None:
    """The same through RLIMIT_FSIZE (EFBIG, no root needed), on `teleop-app` itself."""
    out = tmp_path / "rec"
    app = AppProcess(tmp_path, out, fps=30.0, file_size_limit=300 * 1024)
    try:
        app.record(frames=5)
        app.save()
        app.press(" ")
        s = app.wait_for(lambda s: s["error"] is not None and not s["recording"])
        assert "File too large" in s["error"] and "error: recording stopped" in s["message"]
        assert app.alive() and app.status()["loop_hz"] > 50
        app.record(frames=3)  # a new episode starts at once: the limit is per file
        app.save()
    finally:
        code = app.stop()
    assert code == 0, f"teleop-app exited with {code}"
    report = check_dataset(out)
    assert report.ok and len(report.good) == 2 and not report.partial
