"""The headset path end to end without a browser: a real WebSocket client streams XR
frames into the real server, the control loop drives the twin, /api/status reports."""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path

import aiohttp
import numpy as np
import pytest

from robograsp.data.check import check_dataset
from robograsp.tasks.registry import get_task
from teleop_app.app import TeleopApp
from tests.teleop_app.conftest import run_async, start_app

RATE = 90.0  # Quest frame rate [Hz]


def sent_ms() -> float:
    """A frame's `t`: the sender's clock in ms, as the page sends its XR frame time (the
    app judges a pose's age from it; teleop/xr_input.py SenderClock)."""
    return time.monotonic() * 1000.0


def xr_frame(seq: int, pos: list[float], squeeze: float = 0.0, trigger: float = 0.0,
             a: float = 0.0, b: float = 0.0) -> str:
    return json.dumps({"v": 1, "type": "xr_frame", "seq": seq, "t": sent_ms(),
                       "head": {"p": [0.0, 1.6, 0.0], "q": [0, 0, 0, 1]},
                       "controllers": {"right": {"p": pos, "q": [0, 0, 0, 1],
                                                 "buttons": [trigger, squeeze, 0, 0, a, b],
                                                 "axes": [0, 0, 0, 0]}}})


class Headset:
    """A scripted headset: a path of controller positions streamed at RATE."""

    def __init__(self, ws: aiohttp.ClientWebSocketResponse) -> None:
        self.ws = ws
        self.seq = 0

    async def hold(self, pos: list[float], seconds: float, **buttons: float) -> None:
        for _ in range(int(seconds * RATE)):
            await self.send(pos, **buttons)

    async def move(self, start: list[float], end: list[float], seconds: float,
                   **buttons: float) -> None:
        n = int(seconds * RATE)
        for k in range(1, n + 1):
            p = np.asarray(start) + (np.asarray(end) - np.asarray(start)) * k / n
            await self.send(list(p), **buttons)

    async def send(self, pos: list[float], **buttons: float) -> None:
        await self.ws.send_str(xr_frame(self.seq, pos, **buttons))
        self.seq += 1
        await asyncio.sleep(1.0 / RATE)


async def _status(session: aiohttp.ClientSession, base: str) -> dict:
    async with session.get(f"{base}/api/status") as r:
        return await r.json()


def _base(app: TeleopApp) -> str:
    return f"http://127.0.0.1:{app.cfg.xr_port}"


def test_clutched_motion_moves_the_twin_and_release_holds(app: TeleopApp) -> None:
    async def scenario() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"{_base(app)}/ws") as ws:
                hs = Headset(ws)
                p0 = [0.1, 1.2, -0.3]
                await hs.hold(p0, 0.3)
                s0 = await _status(session, _base(app))
                assert not s0["engaged"] and s0["xr_clients"] == 1
                # XR: -z forward, +x right, +y up  ->  base: +x, -y, +z
                p1 = [0.1 - 0.06, 1.2 + 0.05, -0.3 - 0.10]
                await hs.hold(p0, 0.2, squeeze=1.0)
                await hs.move(p0, p1, 1.0, squeeze=1.0)
                await hs.hold(p1, 1.0, squeeze=1.0)
                s1 = await _status(session, _base(app))
                assert s1["engaged"]
                moved = np.subtract(s1["ee_pos"], s0["ee_pos"])
                np.testing.assert_allclose(moved, [0.10, 0.06, 0.05], atol=0.01)
                assert s1["pose_hz"] > 40
                # Released: the hand wanders, the arm holds.
                await hs.hold(p1, 0.2)
                s2 = await _status(session, _base(app))
                await hs.move(p1, p0, 0.6)
                await hs.hold(p0, 0.3)
                s3 = await _status(session, _base(app))
                assert not s3["engaged"]
                np.testing.assert_allclose(s3["ee_pos"], s2["ee_pos"], atol=0.002)
    run_async(scenario())


def test_silent_stream_disengages_within_the_watchdog(app: TeleopApp) -> None:
    async def scenario() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"{_base(app)}/ws") as ws:
                hs = Headset(ws)
                p0 = [0.0, 1.2, -0.3]
                await hs.hold(p0, 0.3, squeeze=1.0)
                assert (await _status(session, _base(app)))["engaged"]
                await hs.move(p0, [0.0, 1.2, -0.35], 0.2, squeeze=1.0)
                await asyncio.sleep(0.3)  # the headset freezes, grip still "held"
                s = await _status(session, _base(app))
                assert not s["engaged"]
                await asyncio.sleep(0.3)
                s_later = await _status(session, _base(app))
                np.testing.assert_allclose(s_later["ee_pos"], s["ee_pos"], atol=0.002)
    run_async(scenario())


@pytest.mark.parametrize("loop_process", [True, False], ids=["process", "thread"])
def test_a_pose_delayed_on_the_way_is_stale_when_it_arrives(tmp_path: Path,
                                                           loop_process: bool) -> None:
    """From some moment on, every frame reaches the app half a second after the headset sent
    it (held up in the network, or queued behind others in a starved app): after a gap,
    the frames arrive at the headset's rate, each looking new by its arrival. Their `t` says
    when they were sent. The arm must not follow them, and must follow again once the
    frames are on time."""
    app = start_app(tmp_path, loop_process=loop_process)
    delay = 0.5  # [s]

    async def scenario() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"{_base(app)}/ws") as ws:
                hs = Headset(ws)
                p0, p1 = [0.0, 1.2, -0.3], [0.0, 1.2, -0.4]  # p1: 10 cm forward
                await hs.hold(p0, 0.5, squeeze=1.0)
                s0 = await _status(session, _base(app))
                assert s0["engaged"] and s0["pose_delay_ms"] < 100, s0
                # 1.5 s of a move to p1, each frame stamped when made, delivered `delay` later.
                queue: list[tuple[float, str]] = []
                n = int(1.5 * RATE)
                for k in range(n):
                    p = list(np.asarray(p0) + (np.asarray(p1) - np.asarray(p0)) * k / (n - 1))
                    queue.append((time.monotonic(), xr_frame(hs.seq, p, squeeze=1.0)))
                    hs.seq += 1
                    while queue and time.monotonic() - queue[0][0] >= delay:
                        await ws.send_str(queue.pop(0)[1])
                    await asyncio.sleep(1.0 / RATE)
                s1 = await _status(session, _base(app))
                seen = {k: s1[k] for k in ("engaged", "pose_delay_ms", "ee_pos", "safety_state")}
                assert not s1["engaged"] and s1["pose_delay_ms"] > 400, seen
                np.testing.assert_allclose(s1["ee_pos"], s0["ee_pos"], atol=0.003)
                # On time again: the clutch engages afresh (re-anchored, no jump) and the
                # arm follows the hand.
                await hs.hold(p1, 0.3, squeeze=1.0)
                await hs.move(p1, p0, 0.5, squeeze=1.0)
                await hs.hold(p0, 0.5, squeeze=1.0)
                s2 = await _status(session, _base(app))
                assert s2["engaged"] and s2["pose_delay_ms"] < 100, s2
                moved = np.subtract(s2["ee_pos"], s1["ee_pos"])
                np.testing.assert_allclose(moved, [-0.10, 0.0, 0.0], atol=0.015)
    try:
        run_async(scenario())
    finally:
        app.stop()


def test_malformed_messages_are_counted_and_never_move_the_arm(app: TeleopApp) -> None:
    async def scenario() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"{_base(app)}/ws") as ws:
                hs = Headset(ws)
                await hs.hold([0.0, 1.2, -0.3], 0.3, squeeze=1.0)
                before = await _status(session, _base(app))
                bad = ["nope", json.dumps({"v": 1, "type": "xr_frame", "controllers": {
                    "right": {"p": [float("nan"), 0, 0], "q": [0, 0, 0, 1]}}}),
                    xr_frame(0, [50.0, 1.2, -0.3], squeeze=1.0), "{" * 20000]
                for raw in bad:
                    await ws.send_str(raw)
                await asyncio.sleep(0.3)
                after = await _status(session, _base(app))
                assert after["rejected_messages"] - before["rejected_messages"] == len(bad)
                np.testing.assert_allclose(after["ee_pos"], before["ee_pos"], atol=0.002)
    run_async(scenario())


def test_buttons_record_save_and_discard(app: TeleopApp) -> None:
    async def scenario() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"{_base(app)}/ws") as ws:
                hs = Headset(ws)
                p = [0.0, 1.2, -0.3]
                await hs.hold(p, 0.1)
                await hs.hold(p, 0.1, a=1.0)   # A: start
                await hs.hold(p, 1.0)
                assert (await _status(session, _base(app)))["recording"]
                await hs.hold(p, 0.1, a=1.0)   # A: stop and save
                await hs.hold(p, 0.3)
                s = await _status(session, _base(app))
                assert not s["recording"] and s["episodes_saved"] == 1
                await hs.hold(p, 0.1, a=1.0)   # A: start another
                await hs.hold(p, 0.5)
                await hs.hold(p, 0.1, b=1.0)   # B: discard it
                await hs.hold(p, 0.3)
                s = await _status(session, _base(app))
                assert not s["recording"] and s["episodes_saved"] == 1
    run_async(scenario())
    report = check_dataset(app.cfg.out)
    assert report.ok and len(report.good) == 1 and not report.partial


def test_token_is_required_when_set(tmp_path: Path) -> None:
    token = "correct-horse-battery"
    app = start_app(tmp_path, token=token)
    base = _base(app)

    async def scenario() -> None:
        async with aiohttp.ClientSession() as session:
            for url in (f"{base}/api/status", f"{base}/api/status?token=wrong", f"{base}/"):
                async with session.get(url) as r:
                    assert r.status == 401, url
            async with session.get(f"{base}/api/status",
                                   headers={"Authorization": f"Bearer {token}"}) as r:
                assert r.status == 200
            async with session.get(f"{base}/api/status?token={token}") as r:
                assert r.status == 200
            with pytest.raises(aiohttp.WSServerHandshakeError) as err:
                await session.ws_connect(f"{base}/ws?token=wrong")
            assert err.value.status == 401
            async with session.ws_connect(f"{base}/ws?token={token}") as ws:
                await ws.send_str(xr_frame(0, [0, 1.2, -0.3]))
                await asyncio.sleep(0.2)
            async with session.get(f"{base}/static/xr.js") as r:
                assert r.status == 200  # static code is public: no state, no control
    try:
        run_async(scenario())
        assert app.xr.frames == 1
    finally:
        app.stop()


def test_https_by_default_with_a_generated_certificate(tmp_path: Path) -> None:
    app = start_app(tmp_path, xr_http=False)
    try:
        assert (tmp_path / "certs" / "cert.pem").is_file()
        assert app.urls()["headset"].startswith("https://")

        async def scenario() -> int:
            async with aiohttp.ClientSession() as session:
                async with session.get(f"https://127.0.0.1:{app.cfg.xr_port}/api/status",
                                       ssl=False) as r:
                    return r.status
        assert run_async(scenario()) == 200
    finally:
        app.stop()
    # The certificate is reused, not regenerated, on the next start.
    before = (tmp_path / "certs" / "cert.pem").read_bytes()
    start_app(tmp_path, xr_http=False).stop()
    assert (tmp_path / "certs" / "cert.pem").read_bytes() == before


def test_releasing_the_clutch_keeps_the_gripper_closed(app: TeleopApp) -> None:
    """An object held with the trigger stays held when the grip is released, even if the
    dashboard's gripper slider was used before."""
    app.loop.set_gripper(0.0)  # the slider was touched earlier

    async def scenario() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"{_base(app)}/ws") as ws:
                hs = Headset(ws)
                p = [0.0, 1.2, -0.3]
                await hs.hold(p, 0.3, squeeze=1.0, trigger=1.0)
                assert (await _status(session, _base(app)))["gripper_command"] == 1.0
                await hs.hold(p, 0.3)  # grip and trigger released
                s = await _status(session, _base(app))
                assert not s["engaged"] and s["gripper_command"] == 1.0
    run_async(scenario())


def test_thumbstick_click_calibrates_the_heading(app: TeleopApp) -> None:
    """docs/teleop.md: face the robot's +x and click the thumbstick. An operator turned
    90° left (facing WebXR -x) clicks it; a hand push straight ahead then moves the arm
    along +x (uncalibrated, the same push would move it along +y)."""
    yaw = [0.0, float(np.sin(np.pi / 4)), 0.0, float(np.cos(np.pi / 4))]  # +90° about y

    def frame(seq: int, pos: list[float], squeeze: float = 0.0, stick: float = 0.0) -> str:
        return json.dumps({"v": 1, "type": "xr_frame", "seq": seq, "t": sent_ms(),
                           "head": {"p": [0.0, 1.6, 0.0], "q": yaw},
                           "controllers": {"right": {"p": pos, "q": [0, 0, 0, 1],
                                                     "buttons": [0, squeeze, 0, stick, 0, 0],
                                                     "axes": [0, 0, 0, 0]}}})

    async def scenario() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"{_base(app)}/ws") as ws:
                seq = 0

                async def send(n: int, pos: list[float], **kw: float) -> None:
                    nonlocal seq
                    for _ in range(n):
                        await ws.send_str(frame(seq, pos, **kw))
                        seq += 1
                        await asyncio.sleep(1.0 / RATE)
                p0 = [0.0, 1.2, -0.3]
                await send(20, p0)
                await send(5, p0, stick=1.0)  # the click (rising edge once)
                await send(10, p0)
                assert (await _status(session, _base(app)))["message"] == \
                    "headset calibrated"
                s0 = await _status(session, _base(app))
                await send(20, p0, squeeze=1.0)
                for k in range(1, 91):  # 10 cm "ahead" of the turned operator: XR -x
                    await send(1, [p0[0] - 0.10 * k / 90, p0[1], p0[2]], squeeze=1.0)
                await send(90, [p0[0] - 0.10, p0[1], p0[2]], squeeze=1.0)
                s1 = await _status(session, _base(app))
                moved = np.subtract(s1["ee_pos"], s0["ee_pos"])
                np.testing.assert_allclose(moved, [0.10, 0.0, 0.0], atol=0.012)
    run_async(scenario())


def test_rolling_the_controller_turns_the_wrist_and_the_episode_records_the_yaw(
        tmp_path: Path) -> None:
    """PickCup-yaw in the app: a headset records an episode while rolling its controller
    40 deg clockwise (seen from behind) with the grip held; the twin's wrist turns 40 deg
    clockwise seen from above, and the saved episode's actions carry that yaw."""
    from robograsp.actions import TOP_DOWN_YAW, wrist_yaw
    from robograsp.data import schema
    from robograsp.data.reader import EpisodeReader

    roll = np.radians(40.0)
    app = start_app(tmp_path, task="pick_cup_yaw", target="grey_mug")
    down = app.robot.spec.tool_down
    measured: list[float] = []

    def frame(seq: int, angle: float, squeeze: float = 0.0, a: float = 0.0) -> str:
        q = [0.0, 0.0, -float(np.sin(angle / 2)), float(np.cos(angle / 2))]  # about XR -z
        return json.dumps({"v": 1, "type": "xr_frame", "seq": seq, "t": sent_ms(),
                           "head": {"p": [0.0, 1.6, 0.0], "q": [0, 0, 0, 1]},
                           "controllers": {"right": {"p": [0.0, 1.2, -0.3], "q": q,
                                                     "buttons": [0, squeeze, 0, 0, a, 0],
                                                     "axes": [0, 0, 0, 0]}}})

    async def scenario() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"{_base(app)}/ws") as ws:
                seq = 0

                async def send(n: int, angle: float | None = None, end: float | None = None,
                               **kw: float) -> None:
                    nonlocal seq
                    for k in range(n):
                        at = angle if end is None else angle + (end - angle) * (k + 1) / n
                        await ws.send_str(frame(seq, at, **kw))
                        seq += 1
                        await asyncio.sleep(1.0 / RATE)
                await send(20, 0.0)
                await send(5, 0.0, a=1.0)  # A: start recording
                await send(20, 0.0, squeeze=1.0)
                await send(int(1.0 * RATE), 0.0, roll, squeeze=1.0)
                await send(int(0.8 * RATE), roll, squeeze=1.0)
                assert (await _status(session, _base(app)))["recording"]
                measured.append(wrist_yaw(app.robot.read_state().ee_pose.quat, down))
                await send(5, roll, squeeze=1.0, a=1.0)  # A: stop and save (then the
                #                                          scene resets: the arm goes home)
                await send(30, roll)
                assert (await _status(session, _base(app)))["episodes_saved"] == 1
    try:
        run_async(scenario())
    finally:
        app.stop()
    assert measured[0] == pytest.approx(-roll, abs=0.03)
    report = check_dataset(app.cfg.out)
    assert report.ok and len(report.good) == 1
    with EpisodeReader(report.good[0]) as ep:
        assert tuple(ep.meta.action_layout) == TOP_DOWN_YAW
        action = ep.array(schema.ACTION)
        assert action.shape[1] == 5
        assert abs(action[0, 3]) < 0.05 and action[-1, 3] == pytest.approx(-roll, abs=0.01)
        assert np.all(np.diff(action[:, 3]) <= 1e-6)  # it turned one way only
        tool = ep.array(schema.EE_POSE)[-1, 3:]
        assert wrist_yaw(tool, down) == pytest.approx(-roll, abs=0.05)


@pytest.mark.parametrize("task,switch_to", [("pick_big", "pick_cup_yaw"),
                                            ("pick_cup_yaw", "pick_big")])
def test_keyboard_z_and_c_turn_the_wrist_only_in_a_wrist_yaw_task(
        tmp_path: Path, task: str, switch_to: str) -> None:
    """Keyboard page: Z turns the wrist 5 deg left a press, C right; in a top-down task the
    keys turn nothing and the status line says why. The dashboard's task switch (a scene
    reset to another task) changes which applies, and a wrist turned in a yaw task is
    top-down again in the next."""
    from robograsp.actions import wrist_yaw
    from teleop_app.teleop.keyboard import TURN_STEP

    app = start_app(tmp_path, task=task)
    down = app.robot.spec.tool_down

    def arm_yaw() -> float:
        return wrist_yaw(app.robot.read_state().ee_pose.quat, down)

    async def keys(ws: aiohttp.ClientWebSocketResponse, pressed: str, turns: bool) -> None:
        goal = arm_yaw() + TURN_STEP * (pressed.count("z") - pressed.count("c"))
        for key in pressed:
            await ws.send_str(json.dumps({"v": 1, "type": "key", "key": key}))
            await asyncio.sleep(0.05)
        for _ in range(100):  # settle: up to 2 s
            await asyncio.sleep(0.02)
            if not turns or abs(arm_yaw() - goal) < 0.01:
                break
        await asyncio.sleep(0.3)

    async def scenario() -> None:
        async with aiohttp.ClientSession() as session, \
                session.ws_connect(f"{_base(app)}/ws?client=keyboard") as ws:
            await keys(ws, "zzzc", task == "pick_cup_yaw")
            assert arm_yaw() == pytest.approx(2 * TURN_STEP if task == "pick_cup_yaw"
                                              else 0.0, abs=0.01)
            app.session.reset_scene(switch_to, get_task(switch_to).target_names[0])
            await asyncio.sleep(0.3)
            assert abs(arm_yaw()) < 0.01  # home: top-down
            await keys(ws, "zzzc", switch_to == "pick_cup_yaw")
            status = await _status(session, _base(app))
            if switch_to == "pick_big":
                assert "holds the wrist top-down" in status["message"]
    try:
        run_async(scenario())
        turned = arm_yaw()
    finally:
        app.stop()
    expected = 2 * TURN_STEP if switch_to == "pick_cup_yaw" else 0.0
    assert turned == pytest.approx(expected, abs=0.01)
