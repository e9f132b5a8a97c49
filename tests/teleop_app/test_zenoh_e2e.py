"""The hardware path across processes: `robograsp arm-node --sim` and `camera-node --sim`
as subprocesses, the app driving them over zenoh on loopback, a scripted headset moving
the twin in the other process; killing the arm node disengages within 1 s and a restart
recovers. Each test has its own key prefix and listen port, so parallel runs never meet."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import aiohttp
import numpy as np
import pytest

from robograsp.bus.session import BusConfig
from teleop_app.app import TeleopApp
from tests.teleop_app.conftest import free_port, run_async, start_app
from tests.teleop_app.test_xr_websocket import Headset

TASK = "pick_big"
START_TIMEOUT = 90.0  # [s] a node imports MuJoCo and builds its scene (slow on a busy CI box)


class Nodes:
    """The node subprocesses of one test, all pointed at the app's loopback endpoint."""

    def __init__(self, endpoint: str, prefix: str, log_dir: Path) -> None:
        self.args = ["--task", TASK, "--zenoh-connect", endpoint, "--zenoh-prefix", prefix]
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, kind: str) -> None:
        log = open(self.log_dir / f"{kind}.log", "ab")  # noqa: SIM115 - closed with the process
        self.procs[kind] = subprocess.Popen(
            [sys.executable, "-m", "robograsp.cli", kind, "--sim", *self.args],
            stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def kill(self, kind: str) -> None:
        proc = self.procs.pop(kind)
        proc.send_signal(signal.SIGKILL)  # no goodbye: the token must vanish by itself
        proc.wait(timeout=10)

    def stop_all(self) -> None:
        for proc in self.procs.values():
            proc.terminate()
        for proc in self.procs.values():
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        self.procs.clear()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[tuple[TeleopApp, Nodes]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = f"test-{uuid.uuid4().hex[:12]}"
    nodes = Nodes(endpoint, prefix, tmp_path)
    nodes.start("arm-node")
    nodes.start("camera-node")
    app = start_app(tmp_path, task=TASK, robot_kind="zenoh", cameras="zenoh",
                    bus=BusConfig(prefix, listen=(endpoint,)))
    try:
        yield app, nodes
    finally:
        app.stop()
        nodes.stop_all()


def wait_for(predicate, timeout: float, what: str, period: float = 0.02) -> float:  # type: ignore[no-untyped-def]
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(period)
    return time.monotonic() - t0


async def _status(session: aiohttp.ClientSession, app: TeleopApp) -> dict:
    async with session.get(f"http://127.0.0.1:{app.cfg.xr_port}/api/status") as r:
        return await r.json()


async def _engage_and_move(hs: Headset, p0: list[float], dz: float) -> list[float]:
    await hs.hold(p0, 0.3, squeeze=1.0)
    p1 = [p0[0], p0[1] + dz, p0[2]]  # XR +y is base +z
    await hs.move(p0, p1, 0.8, squeeze=1.0)
    await hs.hold(p1, 0.6, squeeze=1.0)
    return p1


@pytest.mark.slow
def test_arm_and_camera_nodes_across_processes(rig: tuple[TeleopApp, Nodes]) -> None:
    app, nodes = rig
    # The nodes start before the app; which is up first is the machine's business (on a
    # loaded one the arm node was already connected here), so the test waits for it.
    wait_for(lambda: app.robot.ready, START_TIMEOUT, "the arm node")
    wait_for(lambda: all(n["ready"] for k, n in app.status()["nodes"].items()
                         if k.startswith("camera/")), START_TIMEOUT, "both camera nodes")

    async def scenario() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"http://127.0.0.1:{app.cfg.xr_port}/ws") as ws:
                hs = Headset(ws)
                p0 = [0.0, 1.2, -0.3]
                await hs.hold(p0, 0.3)
                s0 = await _status(session, app)
                assert s0["arm_connected"] and not s0["engaged"]
                assert s0["nodes"]["arm/rg6"]["hz"] > 20  # 100 Hz nominal; CI boxes are busy
                # A scripted motion: the twin in the arm node's process follows.
                p1 = await _engage_and_move(hs, p0, 0.08)
                s1 = await _status(session, app)
                assert s1["engaged"]
                moved = np.subtract(s1["ee_pos"], s0["ee_pos"])
                np.testing.assert_allclose(moved, [0.0, 0.0, 0.08], atol=0.012)

                # Kill the arm node mid-motion: noticed within 1 s, teleop disengages,
                # the app stops sending commands.
                streaming = asyncio.ensure_future(hs.hold(p1, 3.0, squeeze=1.0))
                await asyncio.sleep(0.3)
                t_kill = time.monotonic()
                nodes.kill("arm-node")
                while (await _status(session, app))["arm_connected"]:
                    assert time.monotonic() - t_kill < 1.0, "arm loss not noticed within 1 s"
                    await asyncio.sleep(0.02)
                noticed = time.monotonic() - t_kill
                await asyncio.sleep(0.2)
                s2 = await _status(session, app)
                assert not s2["engaged"] and s2["safety_state"] == "arm offline"
                sent = s2["nodes"]["arm/rg6"]["commands_sent"]
                await streaming
                s3 = await _status(session, app)
                assert not s3["arm_connected"] and not s3["engaged"]
                assert s3["nodes"]["arm/rg6"]["commands_sent"] == sent  # nothing sent
                print(f"arm loss noticed after {noticed * 1000:.0f} ms")

                # Restart: it comes back at home, the app re-seeds from it, teleop works.
                nodes.start("arm-node")
                deadline = time.monotonic() + START_TIMEOUT
                while not (await _status(session, app))["arm_connected"]:
                    assert time.monotonic() < deadline, "arm node did not come back"
                    await hs.hold(p0, 0.1)  # released: no engagement while it is away
                s4 = await _status(session, app)
                assert not s4["engaged"]
                np.testing.assert_allclose(s4["ee_pos"], s0["ee_pos"], atol=0.01)
                await hs.hold(p0, 0.3)
                await _engage_and_move(hs, p0, -0.06)
                s5 = await _status(session, app)
                assert s5["engaged"]
                np.testing.assert_allclose(np.subtract(s5["ee_pos"], s4["ee_pos"]),
                                           [0.0, 0.0, -0.06], atol=0.012)
    run_async(scenario())

    snapshot = app.rig.latest()
    assert snapshot is not None
    for camera in ("front", "wrist"):
        image = snapshot.images[camera]
        assert image.shape == (240, 320, 3) and image.std() > 5  # a real render
    status = app.status()
    assert status["nodes"]["camera/front"]["hz"] > 5
    assert status["nodes"]["arm/rg6"]["rejected"] == 0
