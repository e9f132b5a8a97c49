"""SenderClock: a pose's delay on the way, from its sender's clock and its arrival.

An hour of a 60 Hz headset is simulated on made-up clocks (no sleeping): the two clocks
run at different rates and the network jitters, which must never add up to a stale pose;
a stall that holds frames back must show as their delay.
"""

from __future__ import annotations

import numpy as np
import pytest

from teleop_app.teleop.xr_input import SenderClock

HZ = 60.0
STALE_AFTER = 0.2  # [s] SafetyConfig's default


def _hour(ppm: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Send times on the headset's clock and arrival times on the app's, for an hour: the
    headset's clock is `ppm` parts per million fast, its origin 1000 s off the app's, and
    each frame takes 1 to 6 ms to arrive."""
    rng = np.random.default_rng(seed)
    sent = np.arange(int(3600 * HZ)) / HZ  # true time
    arrival = sent + 0.001 + rng.uniform(0.0, 0.005, sent.size)
    return 1000.0 + sent * (1.0 + ppm * 1e-6), arrival


@pytest.mark.parametrize("ppm", [-50.0, 0.0, 50.0])
def test_an_hour_of_drifting_clocks_and_jitter_never_looks_stale(ppm: float) -> None:
    clock = SenderClock()
    t, arrival = _hour(ppm)
    delays = np.array([clock.delay(a, b) for a, b in zip(t, arrival)])
    assert delays.min() >= 0.0
    # Only the jitter (5 ms) and, for a slow clock, the drift not yet absorbed remain.
    assert delays.max() < 0.02, delays.max()
    assert delays.max() < STALE_AFTER / 5


def test_frames_held_back_by_a_stall_arrive_with_their_delay() -> None:
    clock = SenderClock()
    t, arrival = _hour(20.0)
    t, arrival = t[: int(600 * HZ)], arrival[: int(600 * HZ)].copy()
    # From minute 5, for 0.5 s nothing gets through; the frames sent meanwhile arrive
    # together when it clears, then the stream is on time again.
    stall = (arrival > 300.0) & (arrival < 300.5)
    arrival[stall] = 300.5
    delays = np.array([clock.delay(a, b) for a, b in zip(t, arrival)])
    assert delays[stall].max() > 0.45 and delays[stall].min() > 0.0
    assert (delays[stall] > STALE_AFTER).sum() >= int(0.25 * HZ)  # those sent > 0.2 s before
    assert delays[arrival > 301.0].max() < 0.01  # on time again: fresh at once


def test_a_steady_lag_stays_visible_for_long() -> None:
    """A delay that sets in and stays (a congested link) is not taken for a new normal
    quickly: the floor rises at most DRIFT seconds a second."""
    clock = SenderClock()
    for k in range(int(10 * HZ)):
        clock.delay(k / HZ, k / HZ + 0.002)
    late = [clock.delay(k / HZ, k / HZ + 0.502) for k in range(int(10 * HZ), int(600 * HZ))]
    assert min(late) > 0.4  # ten minutes on, still 0.44 s late


def test_a_clock_that_goes_back_is_a_new_sender() -> None:
    clock = SenderClock()
    for k in range(100):
        assert clock.delay(500.0 + k / HZ, 10.0 + k / HZ) == pytest.approx(0.0, abs=1e-9)
    # The same name, another clock (starting from 0): its first frame sets the floor.
    assert clock.delay(0.0, 12.0) == 0.0
    assert clock.delay(1 / HZ, 12.0 + 1 / HZ + 0.3) == pytest.approx(0.3, abs=1e-3)
