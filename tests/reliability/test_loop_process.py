"""The control loop in a process of its own (teleop_app/control/process.py): a thread that
holds the app's GIL cannot cost it a tick, a dead loop leaves the arm holding and says so,
and a killed app takes its loop process with it. Real processes, real signals, the twin."""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import time
from pathlib import Path

import aiohttp
import numpy as np
import pytest

from robograsp.data.check import check_episode
from robograsp.errors import ConfigError
from teleop_app.control.process import LoopProcess, LoopProcessError
from tests.reliability.apps import AppProcess
from tests.teleop_app.conftest import run_async, start_app

BACKTRACK = re.compile(r"(a+)+$")


def _hold_the_gil(at_least: float) -> float:
    """One call into CPython's regex engine, which never releases the GIL, lasting at least
    `at_least` [s] (the subject grows until it does); returns how long it held it."""
    n = 16
    while True:
        start = time.perf_counter()
        BACKTRACK.match("a" * n + "b")
        held = time.perf_counter() - start
        if held >= at_least:
            return held
        n += 1


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state not in ("Z", "X")  # a zombie has exited; only its parent's wait is left


def _wait(condition, timeout: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


@pytest.mark.parametrize("loop_process", [True, False], ids=["own process", "app thread"])
def test_a_thread_holding_the_apps_gil_costs_the_loop_no_tick_only_in_its_own_process(
        tmp_path: Path, loop_process: bool) -> None:
    app = start_app(tmp_path, loop_process=loop_process)
    try:
        assert isinstance(app.loop, LoopProcess) == loop_process
        time.sleep(0.5)  # past start-up
        period = 1.0 / app.cfg.control_hz
        # This VM stops every thread for up to ~100 ms once every two minutes, whatever
        # process it is in (docs/reliability.md). If that lands in the window, it is the
        # machine's: a second try tells it apart (two in a row would take minutes).
        for _ in range(2):
            before = app.loop.status().skipped_slots
            held = _hold_the_gil(0.15)  # shorter than the arm state's 0.5 s stale limit
            time.sleep(0.2)  # the loop reports its counters every few ticks
            skipped = app.loop.status().skipped_slots - before
            if not loop_process or skipped <= 2:
                break
        if loop_process:
            assert skipped <= 2, f"{skipped} ticks lost while the app's GIL was held {held:.2f} s"
            assert app.status()["loop_hz"] > 0.9 * app.cfg.control_hz
        else:  # the control case: the same hold stops a loop that shares the GIL
            assert skipped >= 0.5 * held / period, (skipped, held)
    finally:
        app.stop()
    if loop_process:
        assert isinstance(app.loop, LoopProcess) and app.loop.pid is not None
        _wait(lambda: not _running(app.loop.pid), 3.0, "the loop process to exit with the app")


def test_a_killed_loop_process_leaves_the_arm_holding_and_the_status_says_so(
        tmp_path: Path) -> None:
    app = start_app(tmp_path)
    try:
        assert isinstance(app.loop, LoopProcess) and app.loop.pid is not None
        assert app.loop.pid != os.getpid()
        goal = np.array(app.status()["ee_pos"]) + [0.04, 0.0, 0.0]
        app.start_recording()  # an episode under way when the loop dies
        app.loop.set_gizmo_target(goal)
        _wait(lambda: np.linalg.norm(np.array(app.status()["ee_pos"]) - goal) < 0.002, 5.0,
              "the arm at the gizmo")
        os.kill(app.loop.pid, signal.SIGKILL)
        _wait(lambda: app.status()["safety_state"].startswith("control process exited"), 2.0,
              "the status to report the dead loop")
        with pytest.raises(LoopProcessError, match="control process exited"):
            app.loop.set_gizmo_target(goal + [0.05, 0.0, 0.0])
        time.sleep(0.5)
        settled = np.array(app.status()["ee_pos"])
        time.sleep(0.5)
        s = app.status()  # the app still serves, and the arm holds the last target
        assert np.linalg.norm(np.array(s["ee_pos"]) - goal) < 2e-3
        assert np.linalg.norm(np.array(s["ee_pos"]) - settled) < 5e-4
        assert s["loop_hz"] == 0.0
        # A keyboard page's jog is refused with the reason, and the page stays connected.
        replies = run_async(_jog_twice(f"http://127.0.0.1:{app.cfg.xr_port}"))
        assert all(r.startswith("error: control process exited") for r in replies), replies
        assert np.linalg.norm(np.array(app.status()["ee_pos"]) - settled) < 5e-4
        # Nothing recorded is lost: the episode saves and checks; the message says both.
        path = app.stop_and_save()
        assert path is not None and path.exists() and check_episode(path) == []
        assert app.message.startswith(f"saved {path.name}")
        assert "scene not reset: control process exited" in app.message
    finally:
        app.stop()


async def _jog_twice(base: str) -> list[str]:
    """Two jog keys over a keyboard page's WebSocket, and for each the first status message
    (they come every 0.2 s) that shows an error, or the last one seen in 2 s."""
    messages = []
    async with aiohttp.ClientSession() as session, \
            session.ws_connect(f"{base}/ws?client=keyboard") as ws:
        for _ in range(2):
            await ws.send_str(json.dumps({"v": 1, "type": "key", "key": "w"}))
            message = ""
            deadline = asyncio.get_running_loop().time() + 2.0
            while not message.startswith("error") and (
                    asyncio.get_running_loop().time() < deadline):
                reply = await ws.receive(timeout=2.0)
                assert reply.type == aiohttp.WSMsgType.TEXT, reply  # still connected
                message = str(json.loads(reply.data).get("message", ""))
            messages.append(message)
    return messages


def test_kill_9_of_the_app_ends_its_loop_process(tmp_path: Path) -> None:
    app = AppProcess(tmp_path, tmp_path / "rec")
    try:
        pid = app.status()["loop_pid"]
        assert isinstance(pid, int) and pid != app.pid and _running(pid)
    finally:
        app.kill()
    # The loop reads EOF on its command pipe as soon as the app's end closes.
    _wait(lambda: not _running(pid), 5.0, f"loop process {pid} to exit after the app's kill")


def test_bad_dashboard_input_is_refused_in_the_caller_and_the_loop_goes_on(
        tmp_path: Path) -> None:
    app = start_app(tmp_path)
    try:
        for bad in ([float("nan"), 0.0, 0.3], [0.4, 0.0], "up"):
            with pytest.raises(ConfigError, match="gizmo target must be 3 finite values"):
                app.loop.set_gizmo_target(bad)  # type: ignore[arg-type]
        with pytest.raises(ConfigError, match="gripper must be a finite number"):
            app.loop.set_gripper(float("inf"))
        goal = np.array(app.status()["ee_pos"]) + [0.0, 0.03, 0.0]
        # A good one after them still drives the arm. Sent again each second as a dragged
        # gizmo is: on a loaded machine the app can miss the arm-state deadline (0.5 s),
        # and the loop then forgets a pending target by design (it holds and re-seeds).
        deadline, last = time.monotonic() + 10.0, -1.0
        while np.linalg.norm(np.array((s := app.status())["ee_pos"]) - goal) >= 0.002:
            assert time.monotonic() < deadline, f"the arm never reached the gizmo {goal}: {s}"
            if time.monotonic() - last > 1.0:
                app.loop.set_gizmo_target(goal)
                last = time.monotonic()
            time.sleep(0.02)
        assert app.loop.alive
    finally:
        app.stop()
