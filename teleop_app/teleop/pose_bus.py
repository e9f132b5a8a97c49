"""The XR pose stream on the zenoh bus, both ways.

PosePublisher re-publishes every valid headset message the XR server receives, unchanged
(the xr_frame contract of xr_messages.py), on `{prefix}/teleop/pose`, so a controller
elsewhere can follow a headset connected here. PoseSubscriber is that controller's end:
it validates each message exactly as the WebSocket path does and feeds XRInput; rejected
messages are counted and never move the arm. Messages from this same process are ignored,
so one app can publish and subscribe without echo.

The bus stream is one more client of this app's operator seat ("headset via the bus"): it
drives only while it holds the seat, like a headset connected here. It claims a free seat
with its first frame; once someone here takes control its frames are dropped (and counted)
until that operator releases the seat or disconnects.
"""

from __future__ import annotations

import zenoh

from robograsp.bus.protocol import Keys
from teleop_app.teleop.operator import Client, OperatorSeat
from teleop_app.teleop.xr_input import XRInput
from teleop_app.teleop.xr_messages import XRMessageError, parse_xr_frame

BUS_CLIENT = Client("bus-pose", "headset via the bus")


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
    """seat: this app's operator seat (None: no seat check, for a bare controller)."""

    def __init__(self, session: zenoh.Session, keys: Keys, xr: XRInput,
                 seat: OperatorSeat | None = None) -> None:
        self.xr, self.seat = xr, seat
        self.rejected = 0  # malformed messages
        self.ignored = 0  # valid frames dropped because another client holds the seat
        self.last_error = ""
        if seat is not None:
            seat.connect(BUS_CLIENT)
        self._sub = session.declare_subscriber(keys.teleop_pose(), self._on_sample,
                                               allowed_origin=zenoh.Locality.REMOTE)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            frame = parse_xr_frame(sample.payload.to_bytes())
        except XRMessageError as exc:
            self.rejected += 1
            self.last_error = str(exc)
            return
        if self.seat is not None and not self.seat.allows(BUS_CLIENT.id):
            self.ignored += 1
            return
        self.xr.push(frame, source=BUS_CLIENT.id)

    def close(self) -> None:
        self._sub.undeclare()
        if self.seat is not None:
            self.seat.disconnect(BUS_CLIENT.id)
