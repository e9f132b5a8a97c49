"""One operator at a time: two real headsets on the real WebSocket, the twin as the arm.

The second headset watches (its motion is dropped and counted) until it takes control
explicitly; the first one is then told who took it, and the hand-over does not jump."""

from __future__ import annotations

import asyncio
import json

import aiohttp
import numpy as np

from teleop_app.app import TeleopApp
from teleop_app.teleop.operator import Client, OperatorSeat
from tests.teleop_app.conftest import run_async
from tests.teleop_app.test_xr_websocket import Headset, _base, _status


async def _control(ws: aiohttp.ClientWebSocketResponse, after: float) -> dict:
    """The `control` part of the first status this client got at or after `after` (the
    app's time.time()); older ones are still queued on the socket."""
    while True:
        msg = await ws.receive(timeout=5.0)
        data = json.loads(msg.data)
        if data.get("type") == "status" and data["time"] >= after:
            return dict(data["control"])


async def _both(*coros: object) -> None:
    await asyncio.gather(*coros)  # type: ignore[arg-type]


def test_a_second_headset_watches_until_it_takes_control(app: TeleopApp) -> None:
    async def scenario() -> None:
        base = _base(app)
        async with aiohttp.ClientSession() as session, \
                session.ws_connect(f"{base}/ws?client=headset") as ws_a, \
                session.ws_connect(f"{base}/ws?client=headset") as ws_b:
            a, b = Headset(ws_a), Headset(ws_b)
            pa, pb = [0.1, 1.2, -0.3], [-0.4, 1.0, 0.2]
            await a.hold(pa, 0.3)  # A's first frames claim the free seat
            s0 = await _status(session, base)
            assert s0["control"]["operator"].startswith("headset") and s0["xr_clients"] == 2
            first = s0["control"]["operator"]
            # B squeezes and sweeps 20 cm while A holds still, unclutched: nothing moves.
            await _both(a.hold(pa, 1.2),
                        b.move(pb, [pb[0], pb[1], pb[2] - 0.2], 1.0, squeeze=1.0))
            s1 = await _status(session, base)
            assert not s1["engaged"]
            np.testing.assert_allclose(s1["ee_pos"], s0["ee_pos"], atol=2e-3)
            assert s1["control"]["ignored_inputs"] >= 60 and s1["control"]["operator"] == first
            view_b = await _control(ws_b, s1["time"])
            assert view_b["you"] is False and view_b["operator"] == first

            await ws_b.send_str(json.dumps({"v": 1, "type": "take_control"}))
            await b.hold(pb, 0.3, squeeze=1.0)  # grip already held on the new headset
            view_a = await _control(ws_a, (await _status(session, base))["time"])
            assert view_a["you"] is False and view_a["taken_by"] not in (None, first), view_a
            s2 = await _status(session, base)
            assert s2["control"]["operator"] == view_a["taken_by"]
            # The clutch re-anchored on B's hand: taking over did not move the arm.
            np.testing.assert_allclose(s2["ee_pos"], s0["ee_pos"], atol=5e-3)
            # Now B drives (10 cm forward = XR -z) and A's sweep is the one ignored.
            await _both(b.move(pb, [pb[0], pb[1], pb[2] - 0.1], 1.0, squeeze=1.0),
                        a.move(pa, [pa[0] + 0.2, pa[1], pa[2]], 1.0, squeeze=1.0))
            await b.hold([pb[0], pb[1], pb[2] - 0.1], 0.8, squeeze=1.0)
            s3 = await _status(session, base)
            moved = np.subtract(s3["ee_pos"], s0["ee_pos"])
            np.testing.assert_allclose(moved, [0.10, 0.0, 0.0], atol=0.015)

    run_async(scenario())
    assert app.seat.operator is None  # both gone: the seat is free again


def test_the_seat_is_claimed_once_and_freed_on_disconnect() -> None:
    seat = OperatorSeat()
    told: list[str] = []
    seat.connect(Client("a", "headset 1"), notify=told.append)
    seat.connect(Client("b", "dashboard 2"))
    assert seat.allows("a") and not seat.allows("b") and seat.ignored == 1
    assert seat.take("b") == "headset 1" and told == [
        "dashboard 2 took control of the robot; you are watching now"]
    assert seat.view("a") == {"operator": "dashboard 2", "clients": 2, "ignored_inputs": 1,
                              "you": False, "taken_by": "dashboard 2"}
    assert not seat.allows("a") and seat.allows("b")
    seat.disconnect("b")
    assert seat.operator is None and seat.allows("a")  # free again: the next move claims it
    assert not seat.allows("ghost")  # a client that never connected never controls

