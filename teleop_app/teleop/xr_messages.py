"""The XR pose-stream message: the contract between web/xr.js and the app.

One JSON object per XR frame, sent by the headset page over the WebSocket:

    {"v": 1, "type": "xr_frame", "seq": 17, "t": 1234.5,
     "head":  {"p": [x, y, z], "q": [x, y, z, w]},
     "controllers": {"right": {"p": [...], "q": [...], "buttons": [...], "axes": [...]},
                     "left":  {...}}}

`t` is the sender's clock in milliseconds, of any origin but steady (the page sends the XR
frame time, a DOMHighResTimeStamp); the app judges a pose's age from it, so a pose delayed
on the way is stale when it arrives (teleop/xr_input.py `SenderClock`). Absent or 0, the
pose is judged by its arrival alone.

Poses are in the WebXR `local-floor` reference space (metres, y up, -z forward) and
quaternions in WebXR's (x, y, z, w) order. `buttons` are values in [0, 1] in xr-standard
gamepad order: 0 trigger, 1 squeeze, 2 touchpad, 3 thumbstick, 4 A/X, 5 B/Y. Anything else
is rejected: a rejected message never moves the robot.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from robograsp.geometry import FloatArray

VERSION = 1
MAX_MESSAGE_BYTES = 16 * 1024
MAX_POSITION = 10.0  # [m] from the reference-space origin; anything further is garbage
TRIGGER, SQUEEZE, TOUCHPAD, THUMBSTICK, BUTTON_A, BUTTON_B = range(6)
HANDS = ("left", "right")


class XRMessageError(ValueError):
    """A pose-stream message that is malformed or out of range (counted, then dropped)."""


@dataclass(frozen=True)
class XRPose:
    """A pose in the XR reference space: position (3,) [m], quaternion (w, x, y, z)."""

    pos: FloatArray
    quat: FloatArray


@dataclass(frozen=True)
class XRController:
    pose: XRPose
    buttons: tuple[float, ...]
    axes: tuple[float, ...]

    def button(self, index: int) -> float:
        return self.buttons[index] if index < len(self.buttons) else 0.0


@dataclass(frozen=True)
class XRFrame:
    seq: int
    t: float
    head: XRPose | None
    controllers: dict[str, XRController]


def _vector(value: object, n: int, field: str) -> FloatArray:
    if not isinstance(value, list) or len(value) != n:
        raise XRMessageError(f"{field}: expected a list of {n} numbers")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise XRMessageError(f"{field}: expected numbers")
    out = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(out)):
        raise XRMessageError(f"{field}: NaN or infinite value")
    return out


def _pose(value: object, field: str) -> XRPose:
    if not isinstance(value, dict):
        raise XRMessageError(f"{field}: expected an object with p and q")
    pos = _vector(value.get("p"), 3, f"{field}.p")
    if np.abs(pos).max() > MAX_POSITION:
        raise XRMessageError(f"{field}.p: more than {MAX_POSITION} m from the origin")
    xyzw = _vector(value.get("q"), 4, f"{field}.q")
    norm = float(np.linalg.norm(xyzw))
    if not 0.9 < norm < 1.1:
        raise XRMessageError(f"{field}.q: not a unit quaternion (norm {norm:.3g})")
    return XRPose(pos, np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]]) / norm)


def _values(value: object, field: str, lo: float, hi: float, max_len: int = 16
            ) -> tuple[float, ...]:
    if value is None:
        return ()
    if not isinstance(value, list) or len(value) > max_len:
        raise XRMessageError(f"{field}: expected a list of at most {max_len} numbers")
    out = _vector(value, len(value), field)
    if out.size and (out.min() < lo or out.max() > hi):
        raise XRMessageError(f"{field}: values outside [{lo}, {hi}]")
    return tuple(float(v) for v in out)


def parse_xr_frame(raw: str | bytes) -> XRFrame:
    """Validate one message; raises XRMessageError with the offending field."""
    if len(raw) > MAX_MESSAGE_BYTES:
        raise XRMessageError(f"message of {len(raw)} bytes exceeds {MAX_MESSAGE_BYTES}")
    try:
        msg = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise XRMessageError(f"not JSON: {exc}") from exc
    if not isinstance(msg, dict):
        raise XRMessageError("expected a JSON object")
    if msg.get("v") != VERSION:
        raise XRMessageError(f"unsupported version {msg.get('v')!r}; this app speaks {VERSION}")
    if msg.get("type") != "xr_frame":
        raise XRMessageError(f"unknown type {msg.get('type')!r}")
    seq, t = msg.get("seq", 0), msg.get("t", 0.0)
    if not isinstance(seq, int) or isinstance(seq, bool) or seq < 0:
        raise XRMessageError("seq: expected a non-negative integer")
    if not isinstance(t, (int, float)) or isinstance(t, bool) or not math.isfinite(t):
        raise XRMessageError("t: expected a finite number")
    head = _pose(msg["head"], "head") if msg.get("head") is not None else None
    controllers_raw = msg.get("controllers", {})
    if not isinstance(controllers_raw, dict):
        raise XRMessageError("controllers: expected an object")
    controllers = {}
    for hand, c in controllers_raw.items():
        if hand not in HANDS:
            raise XRMessageError(f"controllers: unknown hand {hand!r}")
        if not isinstance(c, dict):
            raise XRMessageError(f"controllers.{hand}: expected an object")
        controllers[hand] = XRController(
            pose=_pose(c, f"controllers.{hand}"),
            buttons=_values(c.get("buttons"), f"controllers.{hand}.buttons", 0.0, 1.0),
            axes=_values(c.get("axes"), f"controllers.{hand}.axes", -1.0, 1.0),
        )
    return XRFrame(seq=seq, t=float(t), head=head, controllers=controllers)
