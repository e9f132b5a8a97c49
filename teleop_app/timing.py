"""Timing helpers shared by the app's threads: fixed-rate schedules and rate meters."""

from __future__ import annotations

import time
from collections import deque


class FixedRate:
    """A fixed schedule at `hz`: `sleep()` waits for the next slot; a thread that fell
    behind skips the missed slots instead of bursting to catch up."""

    def __init__(self, hz: float) -> None:
        self.period = 1.0 / hz
        self._next = time.monotonic()

    def lateness(self) -> float:
        """How late [s] the current slot started (call at the top of the loop body)."""
        return time.monotonic() - self._next

    def sleep(self) -> None:
        self._next += self.period
        delay = self._next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:
            self._next = time.monotonic()


class RateMeter:
    """Events per second over a sliding window."""

    def __init__(self, window: float = 1.0) -> None:
        self.window = window
        self._times: deque[float] = deque()

    def tick(self, now: float) -> None:
        self._times.append(now)
        self._trim(now)

    def _trim(self, now: float) -> None:
        while self._times and now - self._times[0] > self.window:
            self._times.popleft()

    def rate(self, now: float | None = None) -> float:
        self._trim(time.monotonic() if now is None else now)
        return len(self._times) / self.window
