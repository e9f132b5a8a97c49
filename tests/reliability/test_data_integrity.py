"""Nothing recorded is lost: real processes killed with SIGKILL mid-episode, a disk that
fills up, and two writers racing for the same folder (issue 9, data integrity)."""

from __future__ import annotations

import json
import random
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

from robograsp.data import schema
from robograsp.data.check import check_dataset
from teleop_app.recording.recovery import QUARANTINE_DIR, quarantine_abandoned
from tests.reliability.apps import ROOT, AppProcess, writer_worker
from tests.teleop_app.conftest import start_app

PARTIAL = f"*{schema.FILE_SUFFIX}{schema.PARTIAL_SUFFIX}"


def dataset_check_cli(out: Path) -> subprocess.CompletedProcess[str]:
    """`robograsp dataset check OUT --json`, the command an operator runs."""
    return subprocess.run([sys.executable, "-m", "robograsp.cli", "dataset", "check", str(out),
                           "--json"], capture_output=True, text=True, cwd=ROOT, timeout=60)


@pytest.mark.slow
def test_kill_9_mid_episode_keeps_saved_episodes_and_quarantines_the_partial(
        tmp_path: Path) -> None:
    out = tmp_path / "rec"
    app = AppProcess(tmp_path, out)
    try:
        for _ in range(2):
            app.record(frames=4)
            app.save()
        app.record(frames=6)  # the third episode is being written when the app dies
    finally:
        app.kill()
    saved = sorted(out.glob(f"*{schema.FILE_SUFFIX}"))
    partial = sorted(out.glob(PARTIAL))
    assert len(saved) == 2 and len(partial) == 1, (saved, partial)
    result = dataset_check_cli(out)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(result.stdout)
    assert len(report["good"]) == 2 and not report["bad"] and len(report["partial"]) == 1

    # The next start moves the partial aside and says so, before anything records.
    restarted = start_app(tmp_path, out=out)
    try:
        status = restarted.status()
        assert "moved to" in status["message"] and QUARANTINE_DIR in status["message"]
        assert status["recovery"]["quarantined"] == [
            str(out / QUARANTINE_DIR / partial[0].name)]
    finally:
        restarted.stop()
    assert not list(out.glob(PARTIAL))
    moved = out / QUARANTINE_DIR / partial[0].name
    note = json.loads(moved.with_name(moved.name + ".json").read_text())
    assert note["original"] == str(partial[0]) and "recorder stopped" in note["reason"]
    after = check_dataset(out)  # still the same two good episodes; the partial only listed
    assert after.ok and sorted(after.good) == saved and after.partial == [moved]


def test_random_kills_never_leave_a_bad_episode(tmp_path: Path) -> None:
    """A worker saves small episodes back to back (so a kill often lands inside save()):
    after each SIGKILL every *.hdf5 is a good episode, and at most one partial is left."""
    out = tmp_path / "rec"
    rng = random.Random(9)
    left = 0
    for _ in range(4):
        proc = writer_worker(out, "w", 0)
        assert proc.stdout is not None
        proc.stdout.readline()  # one episode saved: the worker is in its loop
        time.sleep(rng.uniform(0.0, 0.3))
        proc.kill()
        proc.wait(timeout=10)
        report = check_dataset(out)
        assert report.ok and report.good, report.to_json()
        assert len(report.partial) <= left + 1
        left = len(report.partial)
    recovery = quarantine_abandoned(out)
    assert len(recovery.quarantined) == left and not recovery.live
    assert not list(out.glob(PARTIAL)) and check_dataset(out).ok


def test_two_processes_in_one_folder_never_overwrite_each_other(tmp_path: Path) -> None:
    out = tmp_path / "rec"
    n = 15
    start = time.time() + 2.0  # both past their imports, then the same instant
    workers = [writer_worker(out, w, n, collide=True, start_at=start) for w in ("a", "b")]
    lines = []
    for proc in workers:
        stdout, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 0, stderr.decode()
        lines.append([json.loads(line) for line in stdout.decode().splitlines()])
    files = sorted(out.glob(f"*{schema.FILE_SUFFIX}"))
    assert len(files) == 2 * n and not list(out.glob(PARTIAL))
    tags = set()
    for path in files:
        with h5py.File(path, "r") as f:
            tags.add((f.attrs["worker"], int(f.attrs["index"])))
    assert tags == {(w, i) for w in ("a", "b") for i in range(n)}  # each one exactly once
    saved = {json.loads(json.dumps(x))["saved"] for ls in lines for x in ls if "saved" in x}
    assert saved == {str(p) for p in files}
    collisions = sum(ls[-1]["collisions"] for ls in lines)
    assert collisions > 0  # the same names really were tried by both
    assert check_dataset(out).ok


def test_a_live_partial_file_of_another_writer_is_left_alone(tmp_path: Path) -> None:
    """The start-up scan of a second app must not take a recording that is in progress."""
    from tests.data.test_episode_roundtrip import make_cameras, make_meta, make_step
    from robograsp.data.writer import EpisodeWriter

    cams = make_cameras()
    with EpisodeWriter(tmp_path, make_meta(), cams) as writer:
        writer.add_step(**make_step(0, cams))  # type: ignore[arg-type]
        report = quarantine_abandoned(tmp_path)
        assert report.live == [writer.path] and not report.quarantined
        writer.add_step(**make_step(1, cams))  # type: ignore[arg-type]
        path = writer.save(True)
    assert check_dataset(tmp_path).good == [path]
