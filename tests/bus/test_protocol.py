"""Bus messages: round trips, and every malformed payload rejected with the field named."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robograsp.bus.protocol import (ArmCommand, ArmState, BusMessageError, CameraFrame, Keys,
                                    SimWorld)

Q = np.array([0.1, -0.2, 0.3, 0.0, 1.0, -1.5])


def test_arm_messages_round_trip() -> None:
    cmd = ArmCommand.decode(ArmCommand(Q, 0.25, seq=7, stamp=12.5).encode(), n_joints=6)
    np.testing.assert_array_equal(cmd.q, Q)
    assert (cmd.gripper, cmd.seq, cmd.stamp) == (0.25, 7, 12.5)
    state = ArmState(Q, 0.5, seq=3, stamp=1.0, command_seq=7, faults=("watchdog_hold",))
    back = ArmState.decode(state.encode(), n_joints=6)
    np.testing.assert_array_equal(back.q, Q)
    assert back.faults == ("watchdog_hold",) and back.command_seq == 7


def test_camera_frame_round_trip_with_depth_fields() -> None:
    k = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
    depth = np.arange(4 * 3, dtype="<u2").reshape(3, 4)
    frame = CameraFrame("front", "z16", 4, 3, depth.tobytes(), k, seq=1, stamp=2.0,
                        extrinsics=np.eye(4), depth_scale=0.001)
    back = CameraFrame.decode(frame.encode())
    np.testing.assert_array_equal(np.frombuffer(back.data, "<u2").reshape(3, 4), depth)
    np.testing.assert_array_equal(back.intrinsics, k)
    np.testing.assert_array_equal(back.extrinsics, np.eye(4))
    assert back.depth_scale == 0.001


def _cmd(**overrides: object) -> bytes:
    msg = {"v": 1, "type": "arm_command", "seq": 1, "stamp": 0.0, "q": Q.tolist(),
           "gripper": 0.0, **overrides}
    return json.dumps(msg).encode()


@pytest.mark.parametrize("raw, field", [
    (b"not json", "not JSON"),
    (b"[1, 2]", "JSON object"),
    (_cmd(v=2), "unsupported version 2"),
    (_cmd(v=None), "unsupported version"),
    (_cmd(type="arm_state"), "type"),
    (_cmd(q=[0.0] * 5), "q: expected 6 values"),
    (_cmd(q=[0.0, "a", 0, 0, 0, 0]), "q: expected numbers"),
    (_cmd(q=[0.0, True, 0, 0, 0, 0]), "q: expected numbers"),
    (_cmd(gripper=1.5), "gripper"),
    (_cmd(seq=-1), "seq"),
    (_cmd(stamp="now"), "stamp"),
    (b'{"v": 1, "type": "arm_command", "seq": 1, "stamp": 0, "gripper": 0, '
     b'"q": [NaN, 0, 0, 0, 0, 0]}', "q: NaN"),
    (b'{"v": 1, "type": "arm_command", "seq": 1, "stamp": Infinity, "gripper": 0, '
     b'"q": [0, 0, 0, 0, 0, 0]}', "stamp: NaN or infinite"),
    (b" " * 70000, "exceeds"),
])
def test_malformed_commands_name_the_field(raw: bytes, field: str) -> None:
    with pytest.raises(BusMessageError, match=field):
        ArmCommand.decode(raw, n_joints=6)


def test_state_faults_and_world_are_checked() -> None:
    good = json.loads(ArmState(Q, 0.0, 1, 0.0).encode())
    with pytest.raises(BusMessageError, match="faults"):
        ArmState.decode(json.dumps({**good, "faults": [1]}))
    with pytest.raises(BusMessageError, match="command_seq"):
        ArmState.decode(json.dumps({**good, "command_seq": -2}))
    world = json.loads(SimWorld(np.zeros(3), "pick_big", "red", 0.0).encode())
    with pytest.raises(BusMessageError, match="task"):
        SimWorld.decode(json.dumps({**world, "task": 3}))


def _frame(**header: object) -> bytes:
    k = np.eye(3).ravel().tolist()
    h = {"v": 1, "type": "camera_frame", "camera": "front", "encoding": "rgb8", "width": 2,
         "height": 1, "seq": 0, "stamp": 0.0, "intrinsics": k, "bytes": 6, **header}
    head = json.dumps(h).encode()
    return struct.pack("<I", len(head)) + head + bytes(6)


@pytest.mark.parametrize("raw, field", [
    (b"\x01", "shorter"),
    (struct.pack("<I", 999) + b"{}", "header length"),
    (_frame(encoding="png"), "encoding"),
    (_frame(width=3), "needs 9 bytes"),
    (_frame(bytes=5), "bytes: header says 5"),
    (_frame(camera="../etc"), "camera"),
    (_frame(intrinsics=[1.0] * 4), "intrinsics: expected 9"),
    (_frame(encoding="z16", width=3), "depth_scale"),
    (_frame(v=0), "version"),
])
def test_malformed_frames_name_the_field(raw: bytes, field: str) -> None:
    with pytest.raises(BusMessageError, match=field):
        CameraFrame.decode(raw)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=256))
def test_fuzzed_bytes_only_ever_raise_bus_message_error(raw: bytes) -> None:
    for decode in (ArmCommand.decode, ArmState.decode, SimWorld.decode, CameraFrame.decode):
        try:
            decode(raw)
        except BusMessageError:
            pass


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.sampled_from(["v", "type", "seq", "stamp", "q", "gripper",
                                        "faults", "command_seq"]),
                       st.one_of(st.none(), st.booleans(), st.integers(), st.floats(),
                                 st.text(max_size=5),
                                 st.lists(st.floats(), max_size=8))))
def test_fuzzed_json_only_ever_raise_bus_message_error(msg: dict) -> None:
    for kind, decode in (("arm_command", ArmCommand.decode), ("arm_state", ArmState.decode)):
        try:
            decode(json.dumps({"type": kind, **msg}))
        except BusMessageError:
            pass


def test_keys_refuse_wildcards_and_separators() -> None:
    keys = Keys("lab1/robograsp")
    assert keys.arm_state("rg6") == "lab1/robograsp/arm/rg6/state"
    for bad in ("a/b", "*", "a b", ""):
        with pytest.raises(BusMessageError, match="arm name"):
            keys.arm_command(bad)
    with pytest.raises(BusMessageError, match="prefix"):
        Keys("robo**")
