"""Keyboard teleop for laptop rehearsals: the one map from keys to actions.

The browser page web/keyboard.html sends {"v": 1, "type": "key", "key": <KeyboardEvent.key>}
over the same WebSocket as the headset; the app turns each press into a jog of the
target (through the same safety filter), a gripper change or a recording action.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from teleop_app.teleop.xr_messages import VERSION, XRMessageError

JOG_STEP = 0.01  # [m] per key press
GRIPPER_STEP = 0.25
TURN_STEP = 0.087  # [rad] per key press (5 deg): wrist-yaw tasks only

# key -> (action, argument). Jogs are in the robot base frame (x forward, y left, z up).
KEYMAP: dict[str, tuple[str, tuple[float, ...]]] = {
    "w": ("jog", (JOG_STEP, 0.0, 0.0)), "s": ("jog", (-JOG_STEP, 0.0, 0.0)),
    "a": ("jog", (0.0, JOG_STEP, 0.0)), "d": ("jog", (0.0, -JOG_STEP, 0.0)),
    "r": ("jog", (0.0, 0.0, JOG_STEP)), "f": ("jog", (0.0, 0.0, -JOG_STEP)),
    "q": ("gripper", (-GRIPPER_STEP,)), "e": ("gripper", (GRIPPER_STEP,)),
    "z": ("turn", (TURN_STEP,)), "c": ("turn", (-TURN_STEP,)),
    " ": ("record", ()), "Backspace": ("discard", ()),
}


@dataclass(frozen=True)
class KeyPress:
    key: str


def parse_key(msg: dict[str, object]) -> KeyPress:
    """Validate an already-decoded {"type": "key"} message."""
    if msg.get("v") != VERSION:
        raise XRMessageError(f"unsupported version {msg.get('v')!r}")
    key = msg.get("key")
    if not isinstance(key, str) or key not in KEYMAP:
        raise XRMessageError(f"key: expected one of {sorted(KEYMAP)}")
    return KeyPress(key)


# Short messages that are not XR frames: a key press, {"v": 1, "type": "take_control"}
# (teleop_app/teleop/operator.py), or a headset's pointing at its front-camera panel,
# {"v": 1, "type": "prompt_at", "camera": "front", "x": 0..1, "y": 0..1}.
COMMAND_TYPES = ("key", "take_control", "prompt_at")


@dataclass(frozen=True)
class PointAt:
    """Where on a camera image the headset's ray hit: x, y as fractions of the width and
    height from the top-left corner."""

    camera: str
    x: float
    y: float


def parse_point(msg: dict[str, object]) -> PointAt:
    """Validate an already-decoded {"type": "prompt_at"} message."""
    if msg.get("v") != VERSION:
        raise XRMessageError(f"unsupported version {msg.get('v')!r}")
    if msg.get("camera") != "front":
        raise XRMessageError("prompt_at: camera must be 'front'")
    values = []
    for key in ("x", "y"):
        value = msg.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                0.0 <= float(value) <= 1.0):
            raise XRMessageError(f"prompt_at: {key} must be a number in [0, 1]")
        values.append(float(value))
    return PointAt("front", values[0], values[1])


def is_command_message(raw: str | bytes) -> dict[str, object] | None:
    """The decoded message if it is a key press or a control command, else None (to be
    parsed as an XR frame)."""
    if len(raw) > 256:
        return None
    try:
        msg = json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        return None
    return msg if isinstance(msg, dict) and msg.get("type") in COMMAND_TYPES else None
