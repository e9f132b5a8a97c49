"""Timing helpers shared by the app's threads: fixed-rate schedules and rate meters."""

from __future__ import annotations

import time
from collections import deque


class FixedRate:
    """A fixed schedule at `hz`: `sleep()` waits for the next slot; a thread that fell
    behind skips the missed slots instead of bursting to catch up. min_sleep: sleep at least
    this long [s] even when behind (a real-time thread must never hold a core)."""

    def __init__(self, hz: float, min_sleep: float = 0.0) -> None:
        self.period = 1.0 / hz
        self.min_sleep = min_sleep
        self._next = time.monotonic()

    def lateness(self) -> float:
        """How late [s] the current slot started (call at the top of the loop body)."""
        return time.monotonic() - self._next

    def sleep(self) -> None:
        self._next += self.period
        delay = self._next - time.monotonic()
        if delay > 0:
            time.sleep(max(delay, self.min_sleep))
        else:
            if self.min_sleep > 0:
                time.sleep(self.min_sleep)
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
