"""Pose-stream message validation: good frames parse, everything else is rejected."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleop_app.teleop.xr_messages import (
    MAX_MESSAGE_BYTES, XRMessageError, parse_xr_frame,
)


def frame(**overrides) -> dict:
    msg = {"v": 1, "type": "xr_frame", "seq": 3, "t": 12.5,
           "head": {"p": [0, 1.6, 0], "q": [0, 0, 0, 1]},
           "controllers": {"right": {"p": [0.2, 1.2, -0.3], "q": [0, 0.7071068, 0, 0.7071068],
                                     "buttons": [0.5, 1, 0, 0, 1, 0], "axes": [0, 0, 0.1, -0.2]}}}
    msg.update(overrides)
    return msg


def test_a_good_frame_parses_with_quaternions_reordered() -> None:
    f = parse_xr_frame(json.dumps(frame()))
    right = f.controllers["right"]
    np.testing.assert_allclose(right.pose.pos, [0.2, 1.2, -0.3])
    np.testing.assert_allclose(right.pose.quat, [0.7071068, 0, 0.7071068, 0], atol=1e-6)  # wxyz
    assert right.button(1) == 1.0 and right.button(9) == 0.0
    assert f.head is not None and f.seq == 3


@pytest.mark.parametrize("bad", [
    "not json", "[]", json.dumps(frame(v=2)), json.dumps(frame(type="hello")),
    json.dumps(frame(seq=-1)), json.dumps(frame(seq=True)), json.dumps(frame(t="now")),
    json.dumps(frame(head={"p": [0, 1], "q": [0, 0, 0, 1]})),
    json.dumps(frame(head={"p": [0, 1, 1e9], "q": [0, 0, 0, 1]})),
    json.dumps(frame(head={"p": [0, 1, 0], "q": [0, 0, 0, 5]})),
    json.dumps(frame(head={"p": [0, "1", 0], "q": [0, 0, 0, 1]})),
    json.dumps(frame(controllers={"third": {"p": [0, 0, 0], "q": [0, 0, 0, 1]}})),
    json.dumps(frame(controllers={"right": {"p": [0, 0, 0], "q": [0, 0, 0, 1],
                                            "buttons": [2.0]}})),
    json.dumps(frame(controllers={"right": {"p": [0, 0, 0], "q": [0, 0, 0, 1],
                                            "buttons": [0.0] * 100}})),
    json.dumps(frame(controllers=[1, 2])),
    '{"v": 1, "type": "xr_frame", "head": {"p": [NaN, 0, 0], "q": [0, 0, 0, 1]}}',
    '{"v": 1, "type": "xr_frame", "head": {"p": [Infinity, 0, 0], "q": [0, 0, 0, 1]}}',
    "x" * (MAX_MESSAGE_BYTES + 1),
])
def test_malformed_frames_are_rejected(bad: str) -> None:
    with pytest.raises(XRMessageError):
        parse_xr_frame(bad)


json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=8),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8),
                                                                      children, max_size=5),
    max_leaves=30)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(["v", "type", "seq", "t", "head", "controllers"]),
                       json_values))
def test_fuzzed_messages_either_parse_or_raise_the_one_error(msg: dict) -> None:
    try:
        raw = json.dumps(msg)
    except ValueError:
        return
    try:
        parse_xr_frame(raw)
    except XRMessageError:
        pass
