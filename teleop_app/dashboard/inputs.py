"""What a dashboard tab may send viser: the values the page's own widgets can produce.

viser applies whatever a connected client sends to the shared GUI state, cast to the
input's type: a dropdown takes any string, a slider or a number field any float (nan,
inf, 1e9, outside its min and max), and then runs the input's callbacks in its thread
pool while every other tab is shown the value. The page's widgets cannot produce those;
a modified client can, or any script holding the token. Found by sending them
(tests/security/test_modified_dashboard_client.py): a task "evil" raised a KeyError no
one saw while every tab showed the task as "evil", a nan gripper raised in the loop's
input check, a 1e9 gripper sat in everyone's slider.

`ClientFrameCheck` is what the dashboard proxy (server/dashboard_proxy.py) asks about each
frame a tab sends, before viser sees it; a refused frame is dropped and counted in
/api/status `rejected_messages`. It holds every input to its own declared domain (a
dropdown's options, a slider's or number's min and max, a checkbox's bool, a button's
click), lets a GUI update change nothing but a value (viser's page sends only values),
and refuses a non-finite number in any message (a camera pose, a gizmo drag, a pointer
ray): no widget makes one. The app's own checks behind it stay (the loop's finite and
range checks, the run config's, the session's outcome check): this is the door, not the
only lock.
"""

from __future__ import annotations

import math
from typing import Any

import msgspec
import viser

MAX_TEXT = 4096  # [characters] more than any path or options line an operator types
MAX_ITEMS = 10_000  # values walked per frame looking for a non-finite number


def _non_finite(message: object) -> bool:
    """Whether any number in the decoded frame is nan or infinite (or the frame is too
    big to walk, which no page's message is)."""
    stack, seen = [message], 0
    while stack:
        item = stack.pop()
        seen += 1
        if seen > MAX_ITEMS:
            return True
        if isinstance(item, float) and not math.isfinite(item):
            return True
        if isinstance(item, dict):
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
    return False


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def value_refused(handle: object, value: object) -> str | None:
    """Why `handle` may not take `value` from a tab (None: it may). Inputs of a kind not
    listed here are refused: a new kind needs its domain written down first."""
    if isinstance(handle, viser.GuiButtonHandle):  # a click is `value: true`
        return None if value is True else "a button takes only a click"
    if isinstance(handle, viser.GuiDropdownHandle):
        return None if isinstance(value, str) and value in handle.options else (
            "not one of the dropdown's options")
    if isinstance(handle, (viser.GuiSliderHandle, viser.GuiNumberHandle)):
        if not _number(value) or not math.isfinite(value):  # type: ignore[arg-type]
            return "not a finite number"
        low, high = handle.min, handle.max
        if (low is not None and value < low) or (high is not None and value > high):  # type: ignore[operator]
            return f"outside {low}..{high}"
        return None
    if isinstance(handle, viser.GuiCheckboxHandle):
        return None if isinstance(value, bool) else "a checkbox takes true or false"
    if isinstance(handle, viser.GuiTextHandle):
        return None if isinstance(value, str) and len(value) <= MAX_TEXT else (
            f"not a string of at most {MAX_TEXT} characters")
    return f"a {type(handle).__name__} the dashboard does not check"


class ClientFrameCheck:
    """Called with each binary frame a dashboard tab sends; returns why it is refused, or
    None. The inputs are looked up where viser keeps them, on the server (shared GUI) and
    on each connected client (the per-tab Control folder)."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server

    def _handle(self, uuid: str) -> object | None:
        # viser has no public lookup by uuid; its handlers use this same table
        # (`_handle_gui_updates`). If a viser release moves it, every GUI update is
        # refused (AttributeError below), which the browser tests show at once.
        apis = [self.server.gui] + [c.gui for c in self.server.get_clients().values()]
        for api in apis:
            handle = api._gui_input_handle_from_uuid.get(uuid)  # noqa: SLF001
            if handle is not None:
                return handle
        return None

    def __call__(self, frame: bytes) -> str | None:
        try:
            message: Any = msgspec.msgpack.decode(frame)
        except (msgspec.DecodeError, RecursionError):
            return "not a msgpack message"
        if not isinstance(message, dict) or not isinstance(message.get("type"), str):
            return "not a viser message"
        kind = message["type"]
        if _non_finite(message):
            return f"a non-finite number (or over {MAX_ITEMS} values) in {kind}"
        if kind != "GuiUpdateMessage":
            return None  # viser decodes the rest against its own message classes
        updates, uuid = message.get("updates"), message.get("uuid")
        if not isinstance(updates, dict) or list(updates) != ["value"]:
            return "a GUI update that changes something other than a value"
        if not isinstance(uuid, str):
            return "a GUI update without an input's uuid"
        try:
            handle = self._handle(uuid)
        except AttributeError:
            return "viser's inputs cannot be read (a viser release changed them)"
        if handle is None:
            return None  # no such input (e.g. just removed): viser ignores it
        reason = value_refused(handle, updates["value"])
        if reason is None:
            return None
        return f"{getattr(handle, 'label', None) or type(handle).__name__!r}: {reason}"
