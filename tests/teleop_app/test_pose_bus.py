"""The XR pose stream on the bus: what one app publishes, another follows; malformed
messages are counted and dropped; a process never hears its own poses back."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable

from robograsp.bus.protocol import Keys
from robograsp.bus.session import BusConfig, open_session
from teleop_app.teleop.operator import Client, OperatorSeat
from teleop_app.teleop.pose_bus import PosePublisher, PoseSubscriber
from teleop_app.teleop.xr_input import XRInput
from tests.teleop_app.conftest import free_port
from tests.teleop_app.test_xr_websocket import xr_frame


def test_pose_stream_crosses_the_bus_validated() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = f"test-{uuid.uuid4().hex[:12]}"
    bridge = open_session(BusConfig(prefix, listen=(endpoint,)))
    controller = open_session(BusConfig.node(prefix, connect=(endpoint,)))
    try:
        keys = Keys(prefix)
        remote, local = XRInput(), XRInput()
        sub = PoseSubscriber(controller, keys, remote)
        echo = PoseSubscriber(bridge, keys, local)  # same process as the publisher
        pub = PosePublisher(bridge, keys)
        # Until the subscriber's declaration reaches the publisher, frames go nowhere:
        # send until one arrives (a bounded wait, not a guessed sleep).
        deadline = time.monotonic() + 10.0
        seq = 0
        while remote.frames == 0:
            assert time.monotonic() < deadline, "no frame crossed the bus in 10 s"
            pub(xr_frame(seq, [0.1, 1.2, -0.3], squeeze=1.0))
            seq += 1
            time.sleep(0.02)
        # The pose stream is newest-wins (a congested publisher drops frames rather than
        # queue them: a burst sent to a starved 2-core machine arrived 2 of 10), so frames
        # go at the headset's pace and the newest must be the last one sent.
        for i in range(10):
            pub(xr_frame(seq + i, [0.1, 1.2, -0.3], squeeze=1.0))
            time.sleep(0.02)
        deadline = time.monotonic() + 5.0
        while remote.latest() is None or remote.latest().frame.seq != seq + 9:
            assert time.monotonic() < deadline, (remote.latest(), sub.rejected)
            time.sleep(0.01)
        valid = remote.frames
        # Each kind of bad frame, sent until the subscriber has rejected it (a dropped one
        # proves nothing): none may reach the input.
        for bad in ("not json", xr_frame(seq + 10, [float("nan"), 1.2, -0.3])):
            time.sleep(0.3)  # copies of the previous kind still in flight land first
            wanted, deadline = sub.rejected + 1, time.monotonic() + 5.0
            while sub.rejected < wanted:
                assert time.monotonic() < deadline, (bad, sub.rejected)
                pub(bad)
                time.sleep(0.05)
        assert remote.frames == valid and remote.latest().frame.seq == seq + 9
        assert local.frames == 0 and echo.rejected == 0
        sub.close(), echo.close(), pub.close()
    finally:
        controller.close()
        bridge.close()


def test_bus_poses_drive_only_while_the_bus_holds_the_operator_seat() -> None:
    """The remote headset is one client of this app's seat: it claims a free seat, loses it
    to an explicit take-over here (its frames then never reach the arm's input), and drives
    again once the local operator releases the seat."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = f"test-{uuid.uuid4().hex[:12]}"
    remote_app = open_session(BusConfig(prefix, listen=(endpoint,)))
    here = open_session(BusConfig.node(prefix, connect=(endpoint,)))
    seat = OperatorSeat()
    xr = XRInput()
    sub = PoseSubscriber(here, Keys(prefix), xr, seat)
    pub = PosePublisher(remote_app, Keys(prefix))
    seq = iter(range(10_000))

    def send_until(cond: Callable[[], bool]) -> None:
        deadline = time.monotonic() + 5.0
        while not cond():
            assert time.monotonic() < deadline, (xr.frames, sub.ignored, seat.view())
            pub(xr_frame(next(seq), [0.1, 1.2, -0.3], squeeze=1.0))
            time.sleep(0.02)

    try:
        time.sleep(0.5)  # let the subscriber's declaration reach the publisher
        send_until(lambda: xr.frames > 0)
        assert seat.operator is not None and seat.operator.label == "headset via the bus"
        assert xr.latest().source == "bus-pose"

        seat.connect(Client("dashboard-1", "dashboard 1"))
        assert seat.take("dashboard-1") == "headset via the bus"
        time.sleep(0.2)  # frames in flight before the take-over may still land
        frames = xr.frames
        send_until(lambda: sub.ignored >= 10)
        assert xr.frames == frames, "a watcher's bus frames reached the arm's input"

        seat.release("dashboard-1")
        send_until(lambda: xr.frames > frames)
        assert seat.operator is not None and seat.operator.id == "bus-pose"
    finally:
        sub.close(), pub.close()
        here.close()
        remote_app.close()
    assert seat.view()["clients"] == 1  # closing the subscriber left only the dashboard
