"""The zenoh bus protocol: every key expression and every message schema, in one place.

Nodes (an arm driver, a camera driver) and the app speak only what this module defines;
docs/protocol.md is its user-facing copy. Keys live under a prefix (default `robograsp`),
so several rigs (or parallel tests) can share one network without cross-talk:

    {prefix}/arm/{arm}/command      ArmCommand   app -> arm node
    {prefix}/arm/{arm}/state        ArmState     arm node -> app, at the node's own rate
    {prefix}/arm/{arm}/alive        liveliness token of the arm node
    {prefix}/sim/{arm}/world        SimWorld     sim arm node only: the twin's full qpos
    {prefix}/camera/{cam}/frame     CameraFrame  camera node -> app (colour)
    {prefix}/camera/{cam}/depth     CameraFrame  camera node -> app (aligned depth, optional)
    {prefix}/camera/{cam}/alive     liveliness token, one per camera
    {prefix}/teleop/pose            the XR pose-stream message (teleop_app/teleop/xr_messages)

JSON messages are one UTF-8 object with `"v"` (schema version) and `"type"`. A camera frame
is binary: a 4-byte little-endian header length, the JSON header, then the image bytes.
`stamp` fields are the sender's wall clock (time.time(), seconds): only the sender's own
clock is comparable across machines, so receivers judge freshness by arrival time.

Decoding validates everything; any problem raises BusMessageError naming the field. A
receiver counts and drops such messages: a bad payload never crashes a node.
"""

from __future__ import annotations

import json
import math
import re
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from robograsp.errors import RoboGraspError
from robograsp.geometry import FloatArray

VERSION = 1
DEFAULT_PREFIX = "robograsp"
MAX_JSON_BYTES = 64 * 1024
MAX_FRAME_BYTES = 16 * 1024 * 1024
MAX_JOINTS = 32
MAX_FAULTS = 16
ENCODINGS = ("jpeg", "rgb8", "z16")  # colour JPEG, raw RGB (H, W, 3) u8, depth (H, W) u16 LE
_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")  # one key chunk: no '/', '*', '$', '?', '#'
_HEADER = struct.Struct("<I")


class BusMessageError(RoboGraspError, ValueError):
    """A bus payload that is malformed, of an unknown version or out of range."""


# --- keys ----------------------------------------------------------------------------------
def check_name(name: str, what: str) -> str:
    """A key chunk (prefix part, arm or camera name): letters, digits, '_' and '-'."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise BusMessageError(f"{what} {name!r}: use 1-64 letters, digits, '_' or '-'")
    return name


@dataclass(frozen=True)
class Keys:
    """Key expressions under one prefix (e.g. "robograsp" or "lab1/robograsp")."""

    prefix: str = DEFAULT_PREFIX

    def __post_init__(self) -> None:
        for part in self.prefix.split("/"):
            check_name(part, "bus prefix part")

    def arm_command(self, arm: str) -> str:
        return f"{self.prefix}/arm/{check_name(arm, 'arm name')}/command"

    def arm_state(self, arm: str) -> str:
        return f"{self.prefix}/arm/{check_name(arm, 'arm name')}/state"

    def arm_alive(self, arm: str) -> str:
        return f"{self.prefix}/arm/{check_name(arm, 'arm name')}/alive"

    def sim_world(self, arm: str) -> str:
        return f"{self.prefix}/sim/{check_name(arm, 'arm name')}/world"

    def camera_frame(self, camera: str) -> str:
        return f"{self.prefix}/camera/{check_name(camera, 'camera name')}/frame"

    def camera_depth(self, camera: str) -> str:
        return f"{self.prefix}/camera/{check_name(camera, 'camera name')}/depth"

    def camera_alive(self, camera: str) -> str:
        return f"{self.prefix}/camera/{check_name(camera, 'camera name')}/alive"

    def camera_alive_any(self) -> str:
        return f"{self.prefix}/camera/*/alive"

    def camera_frame_any(self) -> str:
        return f"{self.prefix}/camera/*/frame"

    def teleop_pose(self) -> str:
        return f"{self.prefix}/teleop/pose"


# --- field validation ------------------------------------------------------------------------
def _number(msg: dict[str, Any], key: str, lo: float = -math.inf, hi: float = math.inf
            ) -> float:
    value = msg.get(key)
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise BusMessageError(f"{key}: expected a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise BusMessageError(f"{key}: NaN or infinite value")
    if not lo <= value <= hi:
        raise BusMessageError(f"{key}: {value} outside [{lo}, {hi}]")
    return float(value)


def _integer(msg: dict[str, Any], key: str, lo: int = 0, hi: int = 2**63 - 1) -> int:
    value = msg.get(key)
    if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
        raise BusMessageError(f"{key}: expected an integer in [{lo}, {hi}], got {value!r}")
    return value


def _vector(msg: dict[str, Any], key: str, n: int | None = None, max_len: int = MAX_JOINTS
            ) -> FloatArray:
    value = msg.get(key)
    if not isinstance(value, list) or not 1 <= len(value) <= max_len:
        raise BusMessageError(f"{key}: expected a list of 1..{max_len} numbers")
    if n is not None and len(value) != n:
        raise BusMessageError(f"{key}: expected {n} values, got {len(value)}")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise BusMessageError(f"{key}: expected numbers")
    out = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(out)):
        raise BusMessageError(f"{key}: NaN or infinite value")
    return out


def _envelope(raw: bytes | str, kind: str) -> dict[str, Any]:
    if len(raw) > MAX_JSON_BYTES:
        raise BusMessageError(f"{kind}: {len(raw)} bytes exceeds {MAX_JSON_BYTES}")
    try:
        msg = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise BusMessageError(f"{kind}: not JSON ({exc})") from exc
    return _check_envelope(msg, kind)


def _check_envelope(msg: object, kind: str) -> dict[str, Any]:
    if not isinstance(msg, dict):
        raise BusMessageError(f"{kind}: expected a JSON object")
    if msg.get("v") != VERSION:
        raise BusMessageError(f"{kind}: unsupported version {msg.get('v')!r}; "
                              f"this build speaks {VERSION}")
    if msg.get("type") != kind:
        raise BusMessageError(f"type: expected {kind!r}, got {msg.get('type')!r}")
    return msg


def _dump(kind: str, body: dict[str, Any]) -> bytes:
    return json.dumps({"v": VERSION, "type": kind, **body}, separators=(",", ":")).encode()


def _floats(values: FloatArray) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=np.float64).ravel()]


# --- arm ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ArmCommand:
    """Joint-position targets. q: (N,) [rad]; gripper: 0 open .. 1 closed; seq: the sender's
    counter (echoed in ArmState.command_seq, for round-trip timing); stamp: sender time [s]."""

    q: FloatArray
    gripper: float
    seq: int
    stamp: float

    TYPE = "arm_command"

    def encode(self) -> bytes:
        return _dump(self.TYPE, {"seq": self.seq, "stamp": self.stamp,
                                 "q": _floats(self.q), "gripper": float(self.gripper)})

    @classmethod
    def decode(cls, raw: bytes | str, n_joints: int | None = None) -> "ArmCommand":
        msg = _envelope(raw, cls.TYPE)
        return cls(q=_vector(msg, "q", n_joints), gripper=_number(msg, "gripper", 0.0, 1.0),
                   seq=_integer(msg, "seq"), stamp=_number(msg, "stamp"))


@dataclass(frozen=True)
class ArmState:
    """What an arm reports. q: (N,) measured joint positions [rad]; gripper: measured closure
    0..1; faults: short names of active faults ("watchdog_hold", vendor codes ...), empty when
    healthy; command_seq: seq of the last command applied (-1 before the first)."""

    q: FloatArray
    gripper: float
    seq: int
    stamp: float
    command_seq: int = -1
    faults: tuple[str, ...] = ()

    TYPE = "arm_state"

    def encode(self) -> bytes:
        return _dump(self.TYPE, {"seq": self.seq, "stamp": self.stamp, "q": _floats(self.q),
                                 "gripper": float(self.gripper),
                                 "command_seq": self.command_seq, "faults": list(self.faults)})

    @classmethod
    def decode(cls, raw: bytes | str, n_joints: int | None = None) -> "ArmState":
        msg = _envelope(raw, cls.TYPE)
        faults = msg.get("faults", [])
        if not isinstance(faults, list) or len(faults) > MAX_FAULTS or not all(
                isinstance(f, str) and 0 < len(f) <= 64 for f in faults):
            raise BusMessageError(f"faults: expected at most {MAX_FAULTS} short strings")
        return cls(q=_vector(msg, "q", n_joints), gripper=_number(msg, "gripper", 0.0, 1.0),
                   seq=_integer(msg, "seq"), stamp=_number(msg, "stamp"),
                   command_seq=_integer(msg, "command_seq", -1), faults=tuple(faults))


@dataclass(frozen=True)
class SimWorld:
    """The sim arm node's full MuJoCo qpos, so that other processes (the sim camera node, the
    app's 3D view) can mirror objects as well as the arm. task/target name the scene."""

    qpos: FloatArray
    task: str
    target: str
    stamp: float

    TYPE = "sim_world"

    def encode(self) -> bytes:
        return _dump(self.TYPE, {"stamp": self.stamp, "task": self.task,
                                 "target": self.target, "qpos": _floats(self.qpos)})

    @classmethod
    def decode(cls, raw: bytes | str) -> "SimWorld":
        msg = _envelope(raw, cls.TYPE)
        names = []
        for key in ("task", "target"):
            value = msg.get(key)
            if not isinstance(value, str) or not 0 < len(value) <= 64:
                raise BusMessageError(f"{key}: expected a short string")
            names.append(value)
        return cls(qpos=_vector(msg, "qpos", max_len=4096), task=names[0], target=names[1],
                   stamp=_number(msg, "stamp"))


# --- cameras ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class CameraFrame:
    """One image. data: the encoded bytes (see ENCODINGS); width/height [px]; intrinsics:
    (3, 3) pinhole matrix [px]; extrinsics: (4, 4) camera-to-base transform if the node knows
    it (MuJoCo convention: looks along -z, y up); depth_scale: metres per z16 unit."""

    camera: str
    encoding: str
    width: int
    height: int
    data: bytes
    intrinsics: FloatArray
    seq: int
    stamp: float
    extrinsics: FloatArray | None = None
    depth_scale: float | None = None

    TYPE = "camera_frame"

    def encode(self) -> bytes:
        header: dict[str, Any] = {
            "camera": self.camera, "encoding": self.encoding, "width": self.width,
            "height": self.height, "seq": self.seq, "stamp": self.stamp,
            "intrinsics": _floats(self.intrinsics), "bytes": len(self.data)}
        if self.extrinsics is not None:
            header["extrinsics"] = _floats(self.extrinsics)
        if self.depth_scale is not None:
            header["depth_scale"] = self.depth_scale
        head = _dump(self.TYPE, header)
        return _HEADER.pack(len(head)) + head + self.data

    @classmethod
    def decode(cls, raw: bytes) -> "CameraFrame":
        if len(raw) > MAX_FRAME_BYTES:
            raise BusMessageError(f"camera_frame: {len(raw)} bytes exceeds {MAX_FRAME_BYTES}")
        if len(raw) < _HEADER.size:
            raise BusMessageError("camera_frame: shorter than its 4-byte header length")
        (n,) = _HEADER.unpack_from(raw)
        if not 0 < n <= min(MAX_JSON_BYTES, len(raw) - _HEADER.size):
            raise BusMessageError(f"camera_frame: header length {n} out of range")
        msg = _envelope(raw[_HEADER.size:_HEADER.size + n], cls.TYPE)
        data = bytes(raw[_HEADER.size + n:])
        camera = msg.get("camera")
        check_name(camera, "camera")  # type: ignore[arg-type]
        encoding = msg.get("encoding")
        if encoding not in ENCODINGS:
            raise BusMessageError(f"encoding: {encoding!r}; valid: {', '.join(ENCODINGS)}")
        width, height = _integer(msg, "width", 1, 8192), _integer(msg, "height", 1, 8192)
        if _integer(msg, "bytes") != len(data):
            raise BusMessageError(f"bytes: header says {msg['bytes']}, payload has {len(data)}")
        expected = {"rgb8": width * height * 3, "z16": width * height * 2}.get(encoding)
        if expected is not None and len(data) != expected:
            raise BusMessageError(f"{encoding} frame of {width}x{height} needs {expected} "
                                  f"bytes, got {len(data)}")
        intrinsics = _vector(msg, "intrinsics", 9, 9).reshape(3, 3)
        extrinsics = (_vector(msg, "extrinsics", 16, 16).reshape(4, 4)
                      if "extrinsics" in msg else None)
        scale = _number(msg, "depth_scale", 0.0, 1.0) if "depth_scale" in msg else None
        if encoding == "z16" and scale is None:
            raise BusMessageError("depth_scale: required for z16 frames")
        return cls(camera=camera, encoding=encoding, width=width, height=height, data=data,
                   intrinsics=intrinsics, seq=_integer(msg, "seq"),
                   stamp=_number(msg, "stamp"), extrinsics=extrinsics, depth_scale=scale)
