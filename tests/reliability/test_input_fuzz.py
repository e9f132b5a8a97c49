"""Fuzzing the two ways in (hypothesis): the XR WebSocket of a running app, and the bus
command key of a running arm node. Malformed JSON, wrong types, NaN/Inf, huge values,
oversized messages and floods: the app keeps running, counts every reject, and the robot
target never moves on a rejected message."""

from __future__ import annotations

import asyncio
import json
import time
import uuid
from collections.abc import Callable, Iterator
from typing import Any

import aiohttp
import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from robograsp.bus.protocol import ArmCommand, ArmState, Keys
from robograsp.bus.session import BusConfig, open_session
from robograsp.hardware.sim_arm import SimArmConfig, SimArmDriver
from robograsp.nodes.arm_node import ArmNode, ArmNodeConfig
from robograsp.sim.robot_spec import load_robot_spec
from teleop_app.app import TeleopApp
from teleop_app.teleop.xr_messages import MAX_MESSAGE_BYTES
from tests.teleop_app.conftest import free_port, run_async, start_app
from tests.teleop_app.test_xr_websocket import xr_frame

P0 = [0.0, 1.2, -0.3]
MOVED = [0.0, 1.2, -0.36]  # 6 cm forward: followed if a message carrying it got through
HOLD_MM = 1.0


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TeleopApp]:
    running = start_app(tmp_path_factory.mktemp("fuzz"))
    yield running
    running.stop()


def _moving_frame() -> dict[str, Any]:
    return json.loads(xr_frame(1, MOVED, squeeze=1.0))


def _set(msg: dict[str, Any], path: tuple[str, ...], value: object) -> dict[str, Any]:
    node: Any = msg
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return msg


NAN, INF = float("nan"), float("inf")
_NUMBERS_BAD = [None, "1", True, NAN, INF, -INF, [], {}]  # where a finite number belongs
_VEC3_BAD = [None, "x", 1.0, [], [0, 0], [0, 0, 0, 0], [NAN] * 3, [INF, 0, 0],
             ["a", "b", "c"], [True, False, True], [1e9, 0, 0]]
# Each field with values the protocol (docs/protocol.md, "XR frames") forbids there, so
# every message drawn below must be rejected by construction: nothing is filtered through
# the parser under test, and a parser that starts accepting one of them fails the test.
XR_BAD: dict[tuple[str, ...], list[object]] = {
    ("v",): [None, "1", 0, 2, 1.5, [], {}],
    ("type",): [None, 1, "", "xr_frames", "key ", [], {}],
    ("seq",): [None, "1", -1, 1.5, True, NAN, [], {}],
    ("t",): _NUMBERS_BAD,
    ("head",): ["x", 1, True, [], {"p": [0, 1.6, 0]}],
    ("head", "p"): _VEC3_BAD,
    ("controllers",): [None, "x", 1, True, [], [{"p": [0, 0, 0]}]],
    ("controllers", "right"): [None, "x", 1, True, []],
    ("controllers", "right", "p"): _VEC3_BAD,
    ("controllers", "right", "q"): [None, [], [0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 5.0],
                                    [NAN, 0, 0, 1], [0, 0, 0, INF], ["0", 0, 0, 1]],
    ("controllers", "right", "buttons"): ["x", 1, [2.0], [-0.5], [NAN], [INF], ["1"],
                                          [0.0] * 17, [{}]],
    ("controllers", "right", "axes"): ["x", 1, [1.5], [-1.01], [NAN], ["0"], [0.0] * 17],
}


@st.composite
def bad_message(draw: st.DrawFn) -> str | bytes:
    kind = draw(st.sampled_from(["field", "field", "field", "text", "bytes", "padded",
                                 "hand", "key"]))
    if kind == "field":
        field = draw(st.sampled_from(sorted(XR_BAD)))
        msg = _set(_moving_frame(), field, draw(st.sampled_from(XR_BAD[field])))
        return json.dumps(msg)  # NaN / Infinity as JS literals: what a buggy client sends
    if kind == "text":  # never a JSON object with v == 1
        return draw(st.text(max_size=200).filter(lambda t: '"v"' not in t))
    if kind == "bytes":
        return draw(st.binary(max_size=200).filter(lambda b: b'"v"' not in b))
    if kind == "padded":  # valid content, but over the message size limit
        return json.dumps({**_moving_frame(), "pad": "x" * (MAX_MESSAGE_BYTES + 1)})
    if kind == "hand":
        msg = _moving_frame()
        msg["controllers"][draw(st.sampled_from(["Right", "both", ""]))] = \
            msg["controllers"].pop("right")
        return json.dumps(msg)
    return json.dumps({"v": draw(st.sampled_from([0, 2, "1", None])), "type": "key",
                       "key": draw(st.sampled_from(["w", "nope", " "]))})


async def _status(session: aiohttp.ClientSession, app: TeleopApp) -> dict[str, Any]:
    async with session.get(f"http://127.0.0.1:{app.cfg.xr_port}/api/status") as r:
        return dict(await r.json())


async def _engaged(ws: aiohttp.ClientWebSocketResponse, n: int = 8) -> None:
    for k in range(n):
        await ws.send_str(xr_frame(k, P0, squeeze=1.0))
        await asyncio.sleep(1 / 90)


async def _until(session: aiohttp.ClientSession, app: TeleopApp,
                 holds: Callable[[dict[str, Any]], bool], timeout: float = 10.0
                 ) -> dict[str, Any]:
    """The status once `holds` is true of it, or the last one after `timeout` seconds: the
    server handles a connection's messages in order but answers /api/status on another, so
    what was just sent may not be counted yet."""
    deadline = time.monotonic() + timeout
    s = await _status(session, app)
    while not holds(s) and time.monotonic() < deadline:
        await asyncio.sleep(0.02)
        s = await _status(session, app)
    return s


async def _hold_grip(ws: aiohttp.ClientWebSocketResponse, stop: asyncio.Event) -> None:
    """A headset's steady 90 Hz stream with the grip held, until `stop`: the clutch stays
    engaged however long a status request takes (the watchdog lets go after 0.2 s of
    silence, and a loaded machine can take that long to answer)."""
    k = 0
    while not stop.is_set():
        await ws.send_str(xr_frame(k, P0, squeeze=1.0))
        k += 1
        await asyncio.sleep(1 / 90)


# Every forbidden value of every field, once, in every run: the random batches add
# combinations, this one makes sure no single rejection goes untried by chance.
EVERY_BAD_FIELD = [json.dumps(_set(_moving_frame(), field, value))
                   for field, values in sorted(XR_BAD.items()) for value in values]


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(batch=st.lists(bad_message(), min_size=1, max_size=12))
@example(batch=EVERY_BAD_FIELD)
def test_rejected_ws_messages_are_counted_and_never_move_the_target(
        app: TeleopApp, batch: list[str | bytes]) -> None:

    async def scenario() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"http://127.0.0.1:{app.cfg.xr_port}/ws") as ws:
                stop = asyncio.Event()
                grip = asyncio.create_task(_hold_grip(ws, stop))
                try:
                    before = await _until(session, app, lambda s: s["engaged"])
                    assert before["engaged"], before
                    for raw in batch:  # interleaved with the steady (engaged) stream
                        if isinstance(raw, bytes):
                            await ws.send_bytes(raw)
                        else:
                            await ws.send_str(raw)
                    counted = before["rejected_messages"] + len(batch)
                    after = await _until(session, app,
                                         lambda s: s["rejected_messages"] >= counted)
                finally:
                    stop.set()
                    await grip
        assert after["rejected_messages"] - before["rejected_messages"] == len(batch)
        moved = np.abs(np.subtract(after["target_pos"], before["target_pos"])).max()
        assert moved * 1000 < HOLD_MM, (moved, batch)
    run_async(scenario())


def test_floods_and_oversized_messages_leave_the_app_running(app: TeleopApp) -> None:
    flood = 3000

    async def scenario() -> None:
        async with aiohttp.ClientSession() as session:
            base = f"http://127.0.0.1:{app.cfg.xr_port}"
            before = await _status(session, app)
            async with session.ws_connect(f"{base}/ws") as ws:
                await _engaged(ws)
                start = await _status(session, app)
                bad = json.dumps(_set(_moving_frame(), ("controllers", "right", "p"),
                                      [float("nan"), 0, 0]))
                t0 = time.monotonic()
                for _ in range(flood):
                    await ws.send_str(bad)
                rate = flood / (time.monotonic() - t0)
                await _engaged(ws, 4)
                # The sends return once buffered: the server may still be working through
                # the flood. Wait (bounded) until it has counted what it was sent.
                counted = start["rejected_messages"] + flood
                during = await _until(session, app, lambda s: s["rejected_messages"] >= counted)
            # Over aiohttp's frame limit: the server closes that connection (1009) ...
            async with session.ws_connect(f"{base}/ws") as ws:
                await ws.send_str("x" * (4 * MAX_MESSAGE_BYTES + 1))
                closed = await ws.receive(timeout=5)
                while closed.type not in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED):
                    closed = await ws.receive(timeout=5)
            await asyncio.sleep(0.2)
            after = await _status(session, app)  # ... and goes on serving everyone else
            async with session.ws_connect(f"{base}/ws") as ws:
                await _engaged(ws)
        assert during["rejected_messages"] - start["rejected_messages"] == flood, rate
        assert after["rejected_messages"] - before["rejected_messages"] == flood + 1
        assert np.abs(np.subtract(during["target_pos"], start["target_pos"])).max() < 1e-3
        # Shared 2-core CI box: a flood costs the loop some rate (the speed limit is per tick,
        # so a slower loop is still a safe one); docs/reliability.md has the figures.
        assert during["loop_hz"] > 0.5 * app.cfg.control_hz, (during["loop_hz"], rate)
    run_async(scenario())


# --- the bus -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def arm_node() -> Iterator[tuple[zenoh.Session, Keys, ArmNode]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    keys = Keys(f"fuzz-{uuid.uuid4().hex[:12]}")
    hub = open_session(BusConfig(keys.prefix, listen=(endpoint,)))
    node_session = open_session(BusConfig.node(keys.prefix, connect=(endpoint,)))
    driver = SimArmDriver(load_robot_spec("rg6"), SimArmConfig("pick_big"))
    node = ArmNode(node_session, keys, driver, ArmNodeConfig("rg6", command_timeout=0.2))
    node.start()
    try:
        yield hub, keys, node
    finally:
        node.stop()
        node_session.close()
        hub.close()


def _command_json() -> dict[str, Any]:
    return json.loads(ArmCommand(np.full(6, 0.3), 1.0, 7, time.time()).encode())


# As XR_BAD, for the arm command (docs/protocol.md, "arm_command"); every field is required.
CMD_BAD: dict[str, list[object]] = {
    "v": [None, "1", 0, 2, 1.5, [], {}],
    "type": [None, 1, "", "arm_state", "arm_command ", []],
    "seq": [None, "1", -1, 1.5, True, NAN, []],
    "stamp": _NUMBERS_BAD,
    "gripper": [*_NUMBERS_BAD, -0.01, 1.01, 1e9],
    "q": [None, "x", [], [0.3] * 5, [0.3] * 7, [0.3] * 65, ["0.3"] * 6, [True] * 6,
          [NAN] * 6, [0.3] * 5 + [INF]],
}


@st.composite
def bad_payload(draw: st.DrawFn) -> bytes:
    kind = draw(st.sampled_from(["field", "field", "drop", "bytes", "huge"]))
    msg = _command_json()
    if kind == "field":
        field = draw(st.sampled_from(sorted(CMD_BAD)))
        msg[field] = draw(st.sampled_from(CMD_BAD[field]))
    elif kind == "drop":
        msg.pop(draw(st.sampled_from(sorted(CMD_BAD))))
    elif kind == "bytes":  # never a JSON object with v == 1
        return draw(st.binary(max_size=300).filter(lambda b: b'"v"' not in b))
    else:
        msg["pad"] = "x" * (64 * 1024 + 1)
    return json.dumps(msg).encode()


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(batch=st.lists(bad_payload(), min_size=1, max_size=10))
def test_rejected_bus_commands_are_counted_and_never_reach_the_arm(
        arm_node: tuple[zenoh.Session, Keys, ArmNode], batch: list[bytes]) -> None:
    hub, keys, node = arm_node
    applied, rejected = node.applied, node.rejected
    # BLOCK: zenoh's default for a publisher drops messages when its queue is full, as on
    # a loaded machine; this test counts every message the node sees, so none may be lost
    # on the way (the node's own counting is what it tests).
    publisher = hub.declare_publisher(keys.arm_command("rg6"),
                                      congestion_control=zenoh.CongestionControl.BLOCK)
    try:
        for raw in batch:
            publisher.put(raw)
        deadline = time.monotonic() + 5.0
        while node.rejected < rejected + len(batch):
            assert time.monotonic() < deadline, (node.rejected - rejected, len(batch))
            time.sleep(0.005)
    finally:
        publisher.undeclare()
    assert node.applied == applied and node.rejected == rejected + len(batch)
    assert node.holding  # never commanded: still holding where it is


def test_a_valid_command_still_moves_the_arm_after_the_fuzzing(
        arm_node: tuple[zenoh.Session, Keys, ArmNode]) -> None:
    """The counterpart: the node above was listening all along (not deaf)."""
    hub, keys, node = arm_node
    applied = node.applied
    hub.put(keys.arm_command("rg6"), ArmCommand(np.zeros(6), 0.0, 1, time.time()).encode())
    deadline = time.monotonic() + 5.0
    while node.applied == applied:
        assert time.monotonic() < deadline
        time.sleep(0.005)
    assert ArmState  # the state type the node publishes (see tests/nodes)
