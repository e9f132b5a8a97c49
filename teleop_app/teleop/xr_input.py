"""The headset as a teleop source: newest XR frame in, clutch/gripper/button events out.

Frames arrive on the XR server's thread; the control loop reads only the newest (no
backlog). Button edges (A, B) are detected on arrival so a press shorter than a control
tick is never lost.

A pose's age is judged from when it was sent, not only from when it arrived: a pose held
up on the way (in the network, or queued behind others while the app was starved of CPU)
arrives looking new. Each frame carries its sender's clock (`t`, ms); `SenderClock` finds
how much later than that sender's quickest frame each one arrives, and `ReceivedFrame.sent`
is the arrival time less that delay. The two clocks need no common origin, only to run at
nearly the same rate (`SenderClock.DRIFT`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from teleop_app.teleop.xr_messages import BUTTON_A, BUTTON_B, THUMBSTICK, XRFrame
from teleop_app.timing import RateMeter

PRESS = 0.5
MAX_SENDERS = 64  # sender clocks kept (one per client that sent a frame)


@dataclass(frozen=True)
class ReceivedFrame:
    frame: XRFrame
    received: float  # time.monotonic() on arrival [s]
    source: str = ""  # which client sent it (a change re-anchors the clutch)
    sent: float | None = None  # when it left its sender, on this clock [s] (None: `received`)

    @property
    def sent_at(self) -> float:
        """What the pose's age counts from: its send time where the sender's clock says."""
        return self.received if self.sent is None else self.sent


class SenderClock:
    """How late each frame of one sender arrives, beyond the quickest it has managed.

    `arrival - t` is the transit time plus the (unknown) offset between the clocks; its
    smallest value so far stands for a frame that met no delay, and each frame's excess
    over it is that frame's delay. The floor rises by at most `DRIFT` seconds a second so
    that a sender's clock running slow is absorbed (a quartz clock is within ~50 ppm);
    a delay that persists is therefore seen for a long time (0.2 s for 2000 s). A clock
    that goes back (a new sender behind the same name) starts afresh.
    """

    DRIFT = 1e-4  # [s/s]

    def __init__(self) -> None:
        self._floor: float | None = None
        self._last: tuple[float, float] | None = None  # (t, arrival) of the previous frame

    def delay(self, t: float, arrival: float) -> float:
        """The frame's delay [s] given its sender's time `t` and its arrival [s]."""
        gap = arrival - t
        if self._last is not None and t < self._last[0]:
            self._floor = None  # the sender's clock went back: not the clock we knew
        if self._floor is None:
            self._floor = gap
        else:
            self._floor = min(self._floor + self.DRIFT * (arrival - self._last[1]), gap)  # type: ignore[index]
        self._last = (t, arrival)
        return gap - self._floor


class XRInput:
    """Holds the newest frame of the controlling hand and dispatches button events.

    hand: which controller drives the arm ("right" by default).
    on_button: called with "a", "b" or "thumbstick" (a click) on a press (rising edge), on
    the server thread.
    """

    def __init__(self, hand: str = "right",
                 on_button: Callable[[str], None] | None = None) -> None:
        self.hand = hand
        self.on_button = on_button
        self._lock = threading.Lock()
        self._latest: ReceivedFrame | None = None
        self._pressed = {BUTTON_A: False, BUTTON_B: False, THUMBSTICK: False}
        self.rate = RateMeter()
        self.frames = 0
        self._clocks: dict[str, SenderClock] = {}  # per source
        self.delay_ms = 0.0  # the newest frame's delay on the way [ms]
        # Also handed every frame as it arrives (the control-loop process's slot writer).
        self.on_frame: Callable[[ReceivedFrame], None] | None = None

    def push(self, frame: XRFrame, received: float | None = None, source: str = "") -> None:
        """source: the sending client; when it changes (another operator took the seat)
        buttons already held on the new headset are not taken as presses."""
        now = time.monotonic() if received is None else received
        with self._lock:  # the XR server's and the bus's threads both push
            received_frame = ReceivedFrame(frame, now, source, self._sent(frame, now, source))
            new_source = self._latest is not None and self._latest.source != source
            self._latest = received_frame
            self.frames += 1
        on_frame = self.on_frame
        if on_frame is not None:
            on_frame(received_frame)
        self.rate.tick(now)
        controller = frame.controllers.get(self.hand)
        if controller is None:
            return
        for index, name in ((BUTTON_A, "a"), (BUTTON_B, "b"), (THUMBSTICK, "thumbstick")):
            pressed = controller.button(index) > PRESS
            if (pressed and not self._pressed[index] and not new_source
                    and self.on_button is not None):
                self.on_button(name)
            self._pressed[index] = pressed

    def _sent(self, frame: XRFrame, now: float, source: str) -> float | None:
        """When `frame` left `source`, on this clock (None: it carries no clock, and is
        judged by its arrival alone). Called under the lock."""
        if frame.t <= 0:
            return None
        clock = self._clocks.get(source)
        if clock is None:
            if len(self._clocks) >= MAX_SENDERS:  # clients come and go; keep the newest
                del self._clocks[next(iter(self._clocks))]
            clock = self._clocks[source] = SenderClock()
        delay = clock.delay(frame.t / 1000.0, now)
        self.delay_ms = delay * 1000.0
        return now - delay

    def latest(self) -> ReceivedFrame | None:
        with self._lock:
            return self._latest
