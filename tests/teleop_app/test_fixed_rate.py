"""The control loop's schedule (teleop_app/timing.py) on a simulated clock: a slow tick
does not cost a tick, a long stall is skipped rather than burst through, and ticks never
run ahead of the nominal rate (the per-tick velocity limit relies on it)."""

from __future__ import annotations

from itertools import pairwise

import pytest

from teleop_app.timing import FixedRate, RateMeter


class SimClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


def run(rate: FixedRate, clock: SimClock, body_s: list[float]) -> list[float]:
    """Start times of each tick whose body takes body_s[i] seconds."""
    starts = []
    for work in body_s:
        starts.append(clock.now)
        clock.now += work
        rate.sleep()
    return starts


def test_occasional_overruns_keep_the_nominal_rate() -> None:
    clock = SimClock()
    rate = FixedRate(200.0, clock=clock, sleeper=clock.sleep)
    # Every 10th tick takes 1.6 periods (a GIL hand-off, a render); the others 0.4.
    body = [0.008 if i % 10 == 0 else 0.002 for i in range(2000)]
    starts = run(rate, clock, body)
    ticks_per_s = len(starts) / (starts[-1] - starts[0])
    assert abs(ticks_per_s - 200.0) < 0.5, ticks_per_s
    assert rate.skipped == 0


def test_a_long_stall_skips_slots_instead_of_bursting() -> None:
    clock = SimClock()
    rate = FixedRate(200.0, clock=clock, sleeper=clock.sleep)
    body = [0.001] * 10 + [0.0505] + [0.001] * 10  # one 50 ms stall (10 periods)
    starts = run(rate, clock, body)
    assert rate.skipped == 9
    assert starts[11] == starts[10] + 0.0505  # the first slot after the stall runs at once
    for t in starts[12:]:  # then straight back on the 5 ms grid: no burst of 9 ticks
        assert abs(t / 0.005 - round(t / 0.005)) < 1e-6, t


def test_ticks_never_run_ahead_of_the_schedule() -> None:
    clock = SimClock()
    rate = FixedRate(100.0, min_sleep=1e-4, clock=clock, sleeper=clock.sleep)
    body = [(0.013 if i % 3 == 0 else 0.001) for i in range(900)]
    starts = run(rate, clock, body)
    for k, t in enumerate(starts):
        assert k <= t / 0.01 + 1 + 1e-6, (k, t)  # at most one tick per 10 ms slot
    later = [b - a for a, b in pairwise(starts)]
    assert min(later) >= 1e-4 - 1e-12  # a real-time thread always yields


def test_a_rate_meter_reads_the_true_rate_before_its_window_has_filled() -> None:
    meter = RateMeter(window=1.0)
    assert meter.rate(now=0.0) == 0.0  # nothing yet
    for k in range(61):  # 200 Hz for 0.3 s
        meter.tick(k * 0.005)
    assert meter.rate(now=0.3) == pytest.approx(200.0)
    for k in range(61, 401):  # on to 2 s: the sliding window as before
        meter.tick(k * 0.005)
    assert meter.rate(now=2.0) == pytest.approx(200.0, abs=1.0)
    assert meter.rate(now=3.5) == 0.0  # the stream stopped 1.5 s ago
