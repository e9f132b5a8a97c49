"""The run-time gripper rule (robograsp/actions.py GripperLatch): a learnt closing command
that wobbles closes the fingers once, pre-shaping passes through, and the rule is on by
default in the Policy that evaluation and the app both load."""

from __future__ import annotations

import pytest

from robograsp.actions import GripperLatch


def test_a_wobbling_close_closes_once_and_pre_shaping_passes_through() -> None:
    latch = GripperLatch()
    # Pre-shape (under half closed), then a close whose prediction wobbles, then a release.
    trace = [0.0, 0.3, 0.42, 0.42, 0.8, 0.62, 0.9, 0.55, 0.95, 0.7, 0.3, 0.1, 0.0]
    out = [latch(c) for c in trace]
    assert out[:4] == [0.0, 0.3, 0.42, 0.42]  # the opening before the grasp is unchanged
    assert out[4:10] == [1.0] * 6  # closed from the first clear close to the release
    assert out[10:] == [0.3, 0.1, 0.0]
    closings = sum(1 for a, b in zip(out, out[1:]) if b >= 1.0 > a)
    raw_closings = sum(1 for a, b in zip(trace, trace[1:]) if b > 0.75 >= a)
    assert closings == 1 and raw_closings == 3
    latch.reset()
    assert latch(0.6) == 0.6  # a new rollout starts open


def test_bad_thresholds_are_refused() -> None:
    with pytest.raises(ValueError, match="open_below"):
        GripperLatch(close_above=0.5, open_below=0.6)
