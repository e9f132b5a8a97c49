"""The XR pose stream on the zenoh bus, both ways.

PosePublisher re-publishes every valid headset message the XR server receives, unchanged
(the xr_frame contract of xr_messages.py), on `{prefix}/teleop/pose`, so a controller
elsewhere can follow a headset connected here. PoseSubscriber is that controller's end:
it validates each message exactly as the WebSocket path does and feeds XRInput; rejected
messages are counted and never move the arm. Messages from this same process are ignored,
so one app can publish and subscribe without echo.
"""

from __future__ import annotations

import zenoh

from robograsp.bus.protocol import Keys
from teleop_app.teleop.xr_input import XRInput
from teleop_app.teleop.xr_messages import XRMessageError, parse_xr_frame


class PosePublisher:
    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self._pub = session.declare_publisher(keys.teleop_pose(), express=True)
        self.published = 0

    def __call__(self, raw: str | bytes) -> None:
        self._pub.put(raw)
        self.published += 1

    def close(self) -> None:
        self._pub.undeclare()


class PoseSubscriber:
    def __init__(self, session: zenoh.Session, keys: Keys, xr: XRInput) -> None:
        self.xr = xr
        self.rejected = 0
        self.last_error = ""
        self._sub = session.declare_subscriber(keys.teleop_pose(), self._on_sample,
                                               allowed_origin=zenoh.Locality.REMOTE)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            self.xr.push(parse_xr_frame(sample.payload.to_bytes()))
        except XRMessageError as exc:
            self.rejected += 1
            self.last_error = str(exc)

    def close(self) -> None:
        self._sub.undeclare()
