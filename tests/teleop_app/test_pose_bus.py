"""The XR pose stream on the bus: what one app publishes, another follows; malformed
messages are counted and dropped; a process never hears its own poses back."""

from __future__ import annotations

import time
import uuid

from robograsp.bus.protocol import Keys
from robograsp.bus.session import BusConfig, open_session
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
        time.sleep(0.5)  # let the subscriber's declaration reach the publisher
        for seq in range(10):
            pub(xr_frame(seq, [0.1, 1.2, -0.3], squeeze=1.0))
        pub("not json")
        pub(xr_frame(10, [float("nan"), 1.2, -0.3]))
        deadline = time.monotonic() + 5.0
        while remote.frames < 10 or sub.rejected < 2:
            assert time.monotonic() < deadline, (remote.frames, sub.rejected)
            time.sleep(0.01)
        assert remote.latest().frame.seq == 9
        assert local.frames == 0 and echo.rejected == 0
        sub.close(), echo.close(), pub.close()
    finally:
        controller.close()
        bridge.close()
