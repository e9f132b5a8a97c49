"""The headset as a teleop source: newest XR frame in, clutch/gripper/button events out.

Frames arrive on the XR server's thread; the control loop reads only the newest (no
backlog). Button edges (A, B) are detected on arrival so a press shorter than a control
tick is never lost.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from teleop_app.teleop.xr_messages import BUTTON_A, BUTTON_B, THUMBSTICK, XRFrame
from teleop_app.timing import RateMeter

PRESS = 0.5


@dataclass(frozen=True)
class ReceivedFrame:
    frame: XRFrame
    received: float  # time.monotonic() on arrival [s]
    source: str = ""  # which client sent it (a change re-anchors the clutch)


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
        # Also handed every frame as it arrives (the control-loop process's slot writer).
        self.on_frame: Callable[[ReceivedFrame], None] | None = None

    def push(self, frame: XRFrame, received: float | None = None, source: str = "") -> None:
        """source: the sending client; when it changes (another operator took the seat)
        buttons already held on the new headset are not taken as presses."""
        now = time.monotonic() if received is None else received
        received_frame = ReceivedFrame(frame, now, source)
        with self._lock:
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

    def latest(self) -> ReceivedFrame | None:
        with self._lock:
            return self._latest
