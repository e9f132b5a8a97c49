"""A headset pose is answered when it arrives, not at the next slot of the loop
(control/loop.py), in the loop's own process and in-process: each pose gives a joint
command of its own even when poses come faster than the loop's rate, and the extra ticks
never let the target move faster than the safety filter's speed limit."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from teleop_app.app import TeleopApp
from teleop_app.teleop.xr_messages import parse_xr_frame
from tests.teleop_app.conftest import start_app

RATE_HZ = 50.0  # the loop's slots: slower than the poses below
POSE_HZ = 100.0


def _frame(seq: int, pos: list[float]) -> object:
    return parse_xr_frame(json.dumps({
        "v": 1, "type": "xr_frame", "seq": seq, "t": time.monotonic() * 1000.0,
        "head": {"p": [0.0, 1.6, 0.0], "q": [0, 0, 0, 1]},
        "controllers": {"right": {"p": pos, "q": [0, 0, 0, 1],
                                  "buttons": [0.0, 1.0, 0, 0, 0, 0], "axes": [0, 0, 0, 0]}}}))


def _stream(app: TeleopApp, seconds: float, speed: float) -> list[tuple[float, np.ndarray]]:
    """Poses at POSE_HZ with the clutch held, the hand moving along x at `speed` [m/s];
    returns (time, commanded target) sampled after each pose."""
    samples = []
    start = time.monotonic()
    n = int(POSE_HZ * seconds)
    for k in range(n):
        app.xr.push(_frame(k, [0.1 + speed * k / POSE_HZ, 1.2, -0.3]), source="test")
        samples.append((time.monotonic(), app.loop.status().target.pos.copy()))
        delay = start + (k + 1) / POSE_HZ - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return samples


@pytest.mark.parametrize("loop_process", [True, False], ids=["process", "thread"])
def test_each_pose_gets_its_own_command_even_faster_than_the_loop(
        tmp_path: Path, loop_process: bool) -> None:
    app = start_app(tmp_path, control_hz=RATE_HZ, loop_process=loop_process)
    try:
        time.sleep(0.5)
        before = app.loop.status()
        _stream(app, 2.0, speed=0.02)
        time.sleep(0.2)
        after = app.loop.status()
        sent = int(POSE_HZ * 2.0)
        answered = after.poses_answered - before.poses_answered
        # At the next slot, at most RATE_HZ poses a second could each be answered; answered
        # at once, nearly all of them are (a few coalesce when the machine is busy).
        assert answered > RATE_HZ * 2.0 * 1.3, (answered, sent)
        assert answered >= 0.8 * sent, (answered, sent)
        assert after.pose_ticks - before.pose_ticks >= 0.8 * sent
        assert 0.8 * RATE_HZ < after.loop_hz < 1.2 * RATE_HZ  # the slots keep their rate
        assert app.status()["loop_pose_ticks"] == after.pose_ticks or loop_process
    finally:
        app.stop()


@pytest.mark.parametrize("loop_process", [True, False], ids=["process", "thread"])
def test_extra_ticks_never_beat_the_speed_limit(tmp_path: Path, loop_process: bool) -> None:
    app = start_app(tmp_path, control_hz=RATE_HZ, loop_process=loop_process)
    try:
        time.sleep(0.5)
        limit = app.safety_config.max_speed
        # The hand moves at 1.5x the limit (for too short a time to open a gap the jump
        # rejection would catch): the target follows at the limit, no faster, however
        # many poses (and so ticks) arrive.
        samples = _stream(app, 0.5, speed=1.5 * limit)
        times = np.array([t for t, _ in samples])
        pos = np.array([p for _, p in samples])
        moved = np.linalg.norm(pos[-1] - pos[0])
        assert moved > 0.3 * limit * (times[-1] - times[0]), "the target did not follow"
        # Over every window of 0.2 s the target moved at most limit x window (+ one tick
        # of slack for the sampling instant).
        for i in range(len(times)):
            j = np.searchsorted(times, times[i] + 0.2)
            if j >= len(times):
                break
            step = float(np.linalg.norm(pos[j] - pos[i]))
            allowed = limit * (times[j] - times[i]) + limit / RATE_HZ
            assert step <= allowed, (i, step, allowed)
    finally:
        app.stop()
