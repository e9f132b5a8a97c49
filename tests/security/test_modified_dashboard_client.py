"""A modified dashboard client: viser's own protocol (msgpack frames on the dashboard's
WebSocket, through the proxy, from the app's origin), sending what no widget of the page
can: a dropdown value that is not an option, nan / inf / 1e9 in a slider or a number
field, a button "clicked" with a string, a GUI update of something other than a value, a
gizmo drag or a camera pose with nan in it, garbage frames, an oversized frame.

Nothing here goes through the page's parser or the app's: the frames are built by hand, so
a regression in the check at the door (teleop_app/dashboard/inputs.py) shows here as the
field holding the value, the arm moving or the app's callbacks raising. Every input of
the dashboard is tried, found where viser keeps them, so a new input is tried too.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable, Iterator
from typing import Any

import aiohttp
import msgspec
import numpy as np
import pytest
import viser

from teleop_app.app import TeleopApp
from teleop_app.server.dashboard_proxy import MAX_CLIENT_FRAME
from tests.teleop_app.conftest import run_async, start_app

NAN, INF = float("nan"), float("inf")
# Thrown at every input; what a given input may legitimately hold is skipped (`_legit`).
HOSTILE: list[Any] = ["evil", "", None, [0.5], {"value": 1}, 1e9, -1e9, NAN, INF, -INF,
                      True, False, 0, 0.5, "x" * 5000]


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TeleopApp]:
    running = start_app(tmp_path_factory.mktemp("modified-client"), dashboard=True)
    yield running
    running.stop()


def _camera(**change: Any) -> dict[str, Any]:
    message = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0],
               "position": [1.2, -0.9, 0.9], "fov": 0.7, "near": 0.01, "far": 100.0,
               "image_height": 480, "image_width": 640, "look_at": [0.3, 0.0, 0.1],
               "up_direction": [0.0, 0.0, 1.0]}
    return message | change


def _value(handle: Any, value: Any) -> dict[str, Any]:
    return {"type": "GuiUpdateMessage", "uuid": handle._impl.uuid, "updates": {"value": value}}


def _inputs(app: TeleopApp) -> dict[str, Any]:
    """Every input of the dashboard: the shared GUI and each tab's own (Control folder)."""
    server = app.dashboard.server
    apis = [server.gui] + [c.gui for c in server.get_clients().values()]
    return {uuid: h for api in apis for uuid, h in api._gui_input_handle_from_uuid.items()}


def _legit(handle: Any, value: Any) -> bool:
    """Whether the page's own widget for `handle` could send `value`."""
    if type(handle).__name__ == "GuiProgressBarHandle":  # not exported by viser
        return False  # shown, never sent
    if isinstance(handle, viser.GuiButtonHandle):
        return value is True
    if isinstance(handle, viser.GuiCheckboxHandle):
        return isinstance(value, bool)
    if isinstance(handle, viser.GuiDropdownHandle):
        return value in handle.options
    if isinstance(handle, viser.GuiTextHandle):
        return isinstance(value, str) and len(value) < 1000
    if isinstance(handle, (viser.GuiSliderHandle, viser.GuiNumberHandle)):
        return (isinstance(value, (int, float)) and not isinstance(value, bool)
                and bool(np.isfinite(value)) and handle.min <= value <= handle.max)
    raise AssertionError(f"an input kind this test does not know: {type(handle).__name__}")


class Tab:
    """One dashboard connection speaking viser's protocol by hand."""

    def __init__(self, ws: aiohttp.ClientWebSocketResponse) -> None:
        self.ws = ws
        self._reader = asyncio.ensure_future(self._drain())

    async def _drain(self) -> None:
        async for _ in self.ws:  # the scene and GUI viser sends; not read here
            pass

    async def send(self, message: dict[str, Any] | bytes) -> None:
        frame = message if isinstance(message, bytes) else msgspec.msgpack.encode(message)
        await self.ws.send_bytes(frame)


async def _open(session: aiohttp.ClientSession, app: TeleopApp) -> Tab:
    port = app.cfg.port
    ws = await session.ws_connect(f"ws://127.0.0.1:{port}/",
                                  headers={"Origin": f"http://127.0.0.1:{port}"},
                                  protocols=[f"viser-v{viser.__version__}"])
    tab = Tab(ws)
    # Told apart by id, not counted: a tab closed just before may still be leaving.
    known = set(app.dashboard.server.get_clients())
    await tab.send(_camera())  # viser counts a tab as connected once it has its camera
    await _until(lambda: set(app.dashboard.server.get_clients()) - known, "the tab to join")
    return tab


async def _until(condition: Callable[[], bool], what: str, timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        await asyncio.sleep(0.02)


def _rejected(app: TeleopApp) -> int:
    return int(app.status()["rejected_messages"])


def _ee(app: TeleopApp) -> np.ndarray:
    return np.array(app.status()["ee_pos"])


def test_every_input_refuses_what_its_widget_cannot_send(app: TeleopApp) -> None:
    dashboard = app.dashboard

    async def attack() -> int:
        async with aiohttp.ClientSession() as session:
            tab = await _open(session, app)
            # The channel is real and unfiltered on the way: a value the slider can send
            # takes the seat and closes the gripper half way.
            await tab.send(_value(dashboard.gripper, 0.5))
            await _until(lambda: app.status()["gripper_command"] == 0.5, "the gripper at 0.5")
            before = {uuid: h.value for uuid, h in _inputs(app).items()}
            ee, rejected, sent = _ee(app), _rejected(app), 0
            for handle in _inputs(app).values():
                for value in HOSTILE:
                    if not _legit(handle, value):
                        await tab.send(_value(handle, value))
                        sent += 1
                # Only a value may change: not whether it is enabled, shown or named.
                for updates in ({"disabled": False}, {"visible": False},
                                {"value": handle.value, "label": "hijacked"}):
                    await tab.send({"type": "GuiUpdateMessage", "uuid": handle._impl.uuid,
                                    "updates": updates})
                    sent += 1
            # Frames of one connection are handled in order: once a last legit value has
            # acted, every frame before it has been let through or dropped.
            await tab.send(_value(dashboard.gripper, 0.25))
            await _until(lambda: app.status()["gripper_command"] == 0.25, "the gripper at 0.25")
            after = {uuid: h.value for uuid, h in _inputs(app).items()}
            for uuid, value in before.items():
                if uuid == dashboard.gripper._impl.uuid:
                    value = 0.25
                assert after[uuid] == value, (
                    f"{_inputs(app)[uuid].label!r} went from {value!r} to {after[uuid]!r}")
            status = app.status()
            np.testing.assert_allclose(_ee(app), ee, atol=1e-3)  # nothing moved the arm
            assert not status["recording"], "a button was clicked with a non-click"
            assert app.robot.twin.task.name == "pick_big" and status["loop_hz"] > 0
            assert all(getattr(h, "label", None) != "hijacked" for h in _inputs(app).values())
            assert _rejected(app) - rejected == sent  # each one counted for the operator
            await tab.ws.close()
            return sent

    assert run_async(asyncio.wait_for(attack(), 120.0)) > 100


def test_non_finite_motion_is_dropped_and_a_far_drag_stays_in_the_workspace(
        app: TeleopApp) -> None:
    dashboard = app.dashboard
    low = np.array(dashboard.parts.safety.workspace_min)
    high = np.array(dashboard.parts.safety.workspace_max)
    gizmo = dashboard.gizmo.name

    def drag(position: list[float]) -> dict[str, Any]:
        return {"type": "TransformControlsUpdateMessage", "name": gizmo,
                "wxyz": [1.0, 0.0, 0.0, 0.0], "position": position}

    async def attack() -> None:
        async with aiohttp.ClientSession() as session:
            tab = await _open(session, app)
            await tab.send(_value(dashboard.gripper, 0.0))  # take the seat
            ee, rejected = _ee(app), _rejected(app)
            frames = [drag([NAN, 0.0, 0.3]), drag([0.4, INF, 0.3]), drag([0.4, 0.0, -INF]),
                      {"type": "TransformControlsUpdateMessage", "name": gizmo,
                       "wxyz": [NAN, 0.0, 0.0, 0.0], "position": [0.4, 0.0, 0.3]},
                      _camera(fov=NAN), _camera(position=[INF, 0.0, 0.0]),
                      {"type": "ScenePointerMessage", "event_type": "click",
                       "ray_origin": [NAN, 0.0, 1.0], "ray_direction": [0.0, 0.0, -1.0],
                       "screen_pos": [[0.5, 0.5]], "modifier": None}]
            for frame in frames:
                await tab.send(frame)
            await _until(lambda: _rejected(app) >= rejected + len(frames), "the refusals")
            await asyncio.sleep(0.5)  # what a drag would have moved by now
            np.testing.assert_allclose(_ee(app), ee, atol=1e-3)
            # A finite drag far outside the workspace is the loop's to clamp: the arm
            # goes to the workspace's edge, never past it.
            await tab.send(drag([5.0, -5.0, 5.0]))
            await _until(lambda: np.linalg.norm(_ee(app) - ee) > 0.05, "the arm to move")
            await asyncio.sleep(3.0)
            target = np.array(app.status()["target_pos"])
            assert np.all(target >= low - 1e-6) and np.all(target <= high + 1e-6), target
            reached = _ee(app)
            assert np.all(reached >= low - 0.01) and np.all(reached <= high + 0.01), reached
            await tab.ws.close()

    run_async(asyncio.wait_for(attack(), 60.0))


def test_garbage_is_dropped_and_an_oversized_frame_closes_only_that_tab(
        app: TeleopApp) -> None:
    dashboard = app.dashboard

    async def attack() -> None:
        async with aiohttp.ClientSession() as session:
            tab = await _open(session, app)
            rejected = _rejected(app)
            garbage = [b"\x00\xff not msgpack", msgspec.msgpack.encode([1, 2, 3]),
                       msgspec.msgpack.encode({"type": 5}),
                       msgspec.msgpack.encode({"no": "type"}),
                       b"\x91" * 200_000,  # a list in a list in a list ...
                       msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": 7,
                                               "updates": {"value": 1.0}}),
                       msgspec.msgpack.encode({"type": "GuiUpdateMessage",
                                               "uuid": dashboard.gripper._impl.uuid,
                                               "updates": [["value", 0.9]]}),
                       msgspec.msgpack.encode({"type": "GuiUpdateMessage",
                                               "uuid": dashboard.gripper._impl.uuid,
                                               "updates": {"value": [0.0] * 100_000}})]
            for frame in garbage:
                await tab.send(frame)
            await tab.ws.send_str("a text frame")  # viser's reader takes bytes only
            await _until(lambda: _rejected(app) >= rejected + len(garbage) + 1,
                         f"the refusals (have {_rejected(app) - rejected})")
            # The tab is still served, and still acts with what the page can send.
            await tab.send(_value(dashboard.gripper, 0.75))
            await _until(lambda: app.status()["gripper_command"] == 0.75, "the gripper")
            # A frame over the bound closes this tab's connection, not the dashboard.
            with contextlib.suppress(ConnectionError):  # the proxy may reset it mid-send
                await tab.send(b"\x00" * (MAX_CLIENT_FRAME + 1))
            await _until(lambda: tab.ws.closed, "the oversized tab to be closed")
            other = await _open(session, app)
            await other.send(_value(dashboard.gripper, 0.1))
            await _until(lambda: app.status()["gripper_command"] == 0.1, "a new tab to act")
            await other.ws.close()

    run_async(asyncio.wait_for(attack(), 60.0))
    assert app.status()["loop_hz"] > 0
    assert app.status()["gripper_command"] == 0.1
