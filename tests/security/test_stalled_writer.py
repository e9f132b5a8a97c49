"""A stalled episode writer never blocks the server, and never costs a frame it wrote.

The attack (issue 17): SIGSTOP the episode-writer process mid-episode, then press the next
Start/Stop key. The recorder used to block on its full queue under the app lock, and
`/ws`, `/api/status`, `/api/jobs` and `app.stop()` hung for good; a save that did not
answer in 30 s had its partial file deleted. Here a real app on the twin, its real writer
process and real signals (os.kill): the server answers throughout, the status reports the
stall, and after SIGCONT the episode is saved (marked `stopped_early`), after SIGKILL its
partial sits in quarantine/ with a note; saved episodes never change.

Every wait is a poll with a deadline and every request has a timeout, so the code this
guards against fails these tests instead of hanging them.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import os
import signal
import threading
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import aiohttp
import pytest

from robograsp.data import schema
from robograsp.data.reader import EpisodeReader
from robograsp.data.writer_process import WriterProcess, WriterProcessError
from teleop_app.app import TeleopApp
from teleop_app.recording.recovery import QUARANTINE_DIR
from tests.data.test_episode_roundtrip import make_cameras, make_meta, make_step
from tests.reliability.test_data_integrity import dataset_check_cli
from tests.teleop_app.conftest import run_async, start_app

ANSWER_S = 2.0  # [s] the server's answer while the writer is stopped (~ms when it works)
STALL_REPORTED_S = 6.0  # [s] SIGSTOP -> status says so (the watchdog's 2 s + a loaded box)
STOP_S = 10.0  # [s] app.stop() with the writer stopped
PARTIAL = f"*{schema.FILE_SUFFIX}{schema.PARTIAL_SUFFIX}"


# --- helpers ------------------------------------------------------------------------------
def _poll(condition: Callable[[], Any], timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


def _timed_get(app: TeleopApp, path: str) -> tuple[float, Any]:
    """GET on the app's own server over loopback: (seconds it took, JSON body)."""
    start = time.monotonic()
    url = f"http://127.0.0.1:{app.cfg.xr_port}{path}"
    with urllib.request.urlopen(url, timeout=ANSWER_S + 3) as r:
        body = json.loads(r.read())
    return time.monotonic() - start, body


def _status(app: TeleopApp) -> dict[str, Any]:
    took, body = _timed_get(app, "/api/status")
    assert took < ANSWER_S, f"/api/status took {took:.2f} s"
    return dict(body)


def _press(app: TeleopApp, key: str = " ") -> float:
    """One key on a keyboard page's /ws (space is Start/Stop); seconds until the server's
    next status message came back on it."""
    async def press() -> float:
        async with aiohttp.ClientSession() as s, s.ws_connect(
                f"http://127.0.0.1:{app.cfg.xr_port}/ws?client=keyboard") as ws:
            await ws.receive(timeout=ANSWER_S + 3)  # the first status: connected
            start = asyncio.get_running_loop().time()
            await ws.send_str(json.dumps({"v": 1, "type": "key", "key": key}))
            reply = await ws.receive(timeout=ANSWER_S + 3)
            assert reply.type == aiohttp.WSMsgType.TEXT, reply
            return asyncio.get_running_loop().time() - start
    return run_async(asyncio.wait_for(press(), ANSWER_S + 10))


def _writer_pid(app: TeleopApp) -> int:
    """The writer's pid from /api/status, checked to be our own writer child before any
    signal goes to it."""
    pid = int(_status(app)["writer_pid"])
    with open(f"/proc/{pid}/stat") as f:
        ppid = int(f.read().rsplit(")", 1)[1].split()[1])
    cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    assert ppid == os.getpid() and b"robograsp.data.writer_process" in cmdline
    return pid


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False


def _hashes(out: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(out.glob(f"*{schema.FILE_SUFFIX}"))}


def _record(app: TeleopApp, frames: int) -> None:
    _press(app)
    _poll(lambda: (s := _status(app))["recording"] and s["frames"] >= frames, 30,
          f"{frames} frames recorded")


def _save_one(app: TeleopApp) -> Path:
    """Record and save a short episode with the keys; returns its file."""
    _record(app, 3)
    _press(app)
    status = _poll(lambda: (s := _status(app))["episodes_saved"] >= 1 and s, 30, "a save")
    return Path(status["last_saved"])


def _stop_app(app: TeleopApp) -> float:
    """app.stop() on a thread; its duration (fails past STOP_S, without hanging the run)."""
    start = time.monotonic()
    stopper = threading.Thread(target=app.stop, daemon=True)
    stopper.start()
    stopper.join(STOP_S)
    took = time.monotonic() - start
    assert not stopper.is_alive(), f"app.stop() still running after {took:.1f} s"
    return took


@pytest.fixture
def app(tmp_path: Path) -> Iterator[TeleopApp]:
    running = start_app(tmp_path, fps=20.0)
    yield running
    # Whatever a test left stopped is ended here, so a failed test cannot hang the run.
    pid = running.recorder.writer_pid
    if pid is not None and _running(pid):
        os.kill(pid, signal.SIGKILL)
    stopper = threading.Thread(target=running.stop, daemon=True)
    stopper.start()
    stopper.join(30)


def _serves_while_stopped(app: TeleopApp) -> dict[str, Any]:
    """/api/status, /api/jobs and /ws all answer in time; returns the last status."""
    took_jobs, _ = _timed_get(app, "/api/jobs")
    assert took_jobs < ANSWER_S, f"/api/jobs took {took_jobs:.2f} s"
    took_ws = _press(app, "w")  # a jog key: the page is served and its input handled
    assert took_ws < ANSWER_S, f"/ws answered after {took_ws:.2f} s"
    start = time.monotonic()
    status = _status(app)
    print(f"writer stopped: /api/jobs {took_jobs:.3f} s, /ws {took_ws:.3f} s, "
          f"/api/status {time.monotonic() - start:.3f} s")
    return status


# --- the attack ---------------------------------------------------------------------------
def test_a_stopped_writer_never_blocks_the_server_and_its_episode_is_saved_on_resume(
        app: TeleopApp) -> None:
    out = app.cfg.out
    first = _save_one(app)
    before = _hashes(out)
    _record(app, 5)
    pid = _writer_pid(app)
    stopped_at = time.monotonic()
    os.kill(pid, signal.SIGSTOP)
    try:
        # The watchdog alone: the episode stops taking frames, the status says why.
        stalled = _poll(lambda: (s := _status(app))["writer_stalled"] and s,
                        STALL_REPORTED_S, "the status to report the stalled writer")
        reported_after = time.monotonic() - stopped_at
        assert stalled["recorder_state"] == "writer stalled" and not stalled["recording"]
        _poll(lambda: "stopped responding" in _status(app)["message"], 2.0,
              "the message to say why")  # set by the stall handler a moment later
        # The attack: the next Start/Stop key, with the writer's queue long full.
        assert _press(app) < ANSWER_S
        s = _serves_while_stopped(app)
        assert s["writer_stalled"] and not s["recording"]  # Start refused, and said so
        assert "cannot start recording" in s["message"], s["message"]
    finally:
        os.kill(pid, signal.SIGCONT)
    done = _poll(lambda: (s := _status(app))["episodes_saved"] == 2
                 and not s["writer_stalled"] and s, 30, "the stopped episode to be saved")
    saved = Path(done["last_saved"])
    assert done["recorder_state"] == "idle" and done["message"].startswith(
        f"saved {saved.name}") and "stopped early" in done["message"], done
    with EpisodeReader(saved) as r:  # every frame written before the stall, and marked
        assert len(r) >= 5 and r.meta.extras["stopped_early"] == "the episode writer stalled"
    result = dataset_check_cli(out)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(result.stdout)
    assert sorted(report["good"]) == sorted([str(first), str(saved)]), report
    assert not report["bad"] and not report["partial"], report
    assert {k: v for k, v in _hashes(out).items() if k in before} == before
    _record(app, 3)  # the same writer process records the next episode
    assert _writer_pid(app) == pid
    print(f"stall reported {reported_after:.2f} s after SIGSTOP")


def test_a_killed_stalled_writer_leaves_its_frames_in_quarantine(app: TeleopApp) -> None:
    out = app.cfg.out
    first = _save_one(app)
    before = _hashes(out)
    _record(app, 5)
    pid = _writer_pid(app)
    os.kill(pid, signal.SIGSTOP)
    _press(app)  # Stop + save, into the stopped writer
    _poll(lambda: _status(app)["writer_stalled"], STALL_REPORTED_S, "the stall")
    _serves_while_stopped(app)
    os.kill(pid, signal.SIGKILL)
    s = _poll(lambda: (s := _status(app))["recorder_state"] == "idle" and s, 15,
              "the recorder to give the episode up")
    assert "died (exit code -9)" in s["message"] and QUARANTINE_DIR in s["message"], s
    moved = list((out / QUARANTINE_DIR).glob(PARTIAL))
    assert len(moved) == 1 and not list(out.glob(PARTIAL)), moved
    note = json.loads(moved[0].with_name(moved[0].name + ".json").read_text())
    assert note["original"] == str(out / moved[0].name) and "died" in note["reason"], note
    assert note["size_bytes"] == moved[0].stat().st_size > 0
    result = dataset_check_cli(out)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(result.stdout)
    assert report["good"] == [str(first)] and report["partial"] == [str(moved[0])], report
    assert _hashes(out) == before
    _record(app, 3)  # a fresh writer process takes over and saves the next episode
    assert _writer_pid(app) != pid
    _press(app)
    _poll(lambda: _status(app)["episodes_saved"] == 2, 30, "the next episode saved")
    assert len(_hashes(out)) == 2 and {k: _hashes(out)[k] for k in before} == before


def test_app_stop_returns_with_the_writer_stopped_and_quarantines_its_partial(
        tmp_path: Path) -> None:
    app = start_app(tmp_path, fps=20.0)
    out = app.cfg.out
    pid = app.recorder.writer_pid
    try:
        _save_one(app)
        before = _hashes(out)
        _record(app, 3)
        pid = _writer_pid(app)
        os.kill(pid, signal.SIGSTOP)  # and stop at once, before the watchdog has fired
        took = _stop_app(app)
    finally:
        if pid is not None and _running(pid):
            os.kill(pid, signal.SIGKILL)  # so that a failure cannot hang the run
    assert not _running(pid), "the stopped writer outlived the app"
    moved = list((out / QUARANTINE_DIR).glob(PARTIAL))
    assert len(moved) == 1 and not list(out.glob(PARTIAL)), moved
    assert moved[0].with_name(moved[0].name + ".json").exists()
    assert _hashes(out) == before
    print(f"app.stop() took {took:.2f} s with the writer stopped")


# --- the library: a save that does not answer keeps its file -------------------------------
def test_a_save_that_never_answers_keeps_its_partial(tmp_path: Path) -> None:
    stalls: list[str] = []
    process = WriterProcess(on_stall=stalls.append)
    process.start()
    try:
        cams = make_cameras()
        writer = process.open(tmp_path, make_meta(), cams)
        for t in range(3):
            writer.add_step(**make_step(t, cams))
        assert process.pid is not None
        os.kill(process.pid, signal.SIGSTOP)
        box: dict[str, BaseException | Path] = {}

        def save() -> None:
            try:
                box["result"] = writer.save(success=True)
            except BaseException as exc:  # noqa: BLE001 - checked below
                box["result"] = exc
        saver = threading.Thread(target=save, daemon=True)
        saver.start()
        _poll(lambda: stalls, STALL_REPORTED_S, "the stall to be reported")
        assert process.stalled_for >= 2.0 and saver.is_alive()  # still waiting, not failed
        process.kill("test: the writer is stopped")
        saver.join(10)
        assert isinstance(box.get("result"), WriterProcessError), box
        assert "killed during save: test: the writer is stopped" in str(box["result"])
        size = writer.path.stat().st_size  # never deleted: it may be complete
        writer.discard()  # a later discard does not delete it either
        assert writer.path.exists() and writer.path.stat().st_size == size > 0
    finally:
        process.close()
