"""Timing helpers shared by the app's threads: fixed-rate schedules, rate meters, and the
interpreter's garbage-collection pauses (which stall every thread at once)."""

from __future__ import annotations

import gc
import threading
import time
from collections import deque
from collections.abc import Callable


class FixedRate:
    """A fixed schedule at `hz`: `sleep()` waits for the next slot.

    A thread less than one period behind keeps the schedule: its next slot starts at once,
    so one slow tick does not cost a tick (dropping the overrun instead cost a 200 Hz loop
    3.5 % of its ticks beside five niced dashboard tabs). A thread further behind skips the
    missed slots instead of bursting to catch up. Slots never start early, so over any window no
    more ticks run than the nominal rate allows (a per-tick velocity limit stays a velocity
    limit). min_sleep: sleep at least this long [s] even when behind (a real-time thread
    must never hold a core). clock / sleeper: for tests; default the monotonic clock."""

    def __init__(self, hz: float, min_sleep: float = 0.0,
                 clock: Callable[[], float] = time.monotonic,
                 sleeper: Callable[[float], None] = time.sleep) -> None:
        self.period = 1.0 / hz
        self.min_sleep = min_sleep
        self._clock, self._sleep = clock, sleeper
        self._next = clock()
        self.skipped = 0  # slots given up because the thread was more than a period behind

    def lateness(self) -> float:
        """How late [s] the current slot started (call at the top of the loop body)."""
        return self._clock() - self._next

    def advance(self) -> float:
        """Move to the next slot and return how long [s] to wait for it (at least
        `min_sleep`); for a caller that waits on something else meanwhile."""
        self._next += self.period
        delay = self._next - self._clock()
        if delay > 0:
            return max(delay, self.min_sleep)
        if -delay > self.period:
            missed = int(-delay / self.period)
            self.skipped += missed
            self._next += missed * self.period
        return self.min_sleep

    def sleep(self) -> None:
        delay = self.advance()
        if delay > 0:
            self._sleep(delay)


class RateMeter:
    """Events per second over a sliding window. Until a whole window has passed since the
    first event, over the time since it (a loop that started 0.3 s ago at 200 Hz reads
    200 Hz, not 60)."""

    def __init__(self, window: float = 1.0) -> None:
        self.window = window
        self._times: deque[float] = deque()
        self._first: float | None = None

    def tick(self, now: float) -> None:
        if self._first is None:
            self._first = now
        self._times.append(now)
        self._trim(now)

    def _trim(self, now: float) -> None:
        while self._times and now - self._times[0] > self.window:
            self._times.popleft()

    def rate(self, now: float | None = None) -> float:
        now = time.monotonic() if now is None else now
        self._trim(now)
        since_first = now - self._first if self._first is not None else 0.0
        if since_first >= self.window:
            return len(self._times) / self.window
        # Events strictly after the first, over the time since it.
        return (len(self._times) - 1) / since_first if since_first > 0 else 0.0


class GCPauses:
    """Durations of the interpreter's full (generation-2) collections.

    A full collection holds the GIL for its whole scan, so every thread stalls, the control
    loop included. With torch, ultralytics, MuJoCo and viser loaded, the app's start-up heap
    is ~450k objects, and a full scan took 160-180 ms (beside a training run); the app
    freezes that heap after start-up (gc.freeze), and this shows what the remaining
    collections cost."""

    def __init__(self) -> None:
        self.count = 0
        self.last_ms = 0.0
        self.max_ms = 0.0
        self._started: float | None = None
        self._lock = threading.Lock()

    def install(self) -> None:
        if self._callback not in gc.callbacks:
            gc.callbacks.append(self._callback)

    def remove(self) -> None:
        if self._callback in gc.callbacks:
            gc.callbacks.remove(self._callback)

    def _callback(self, phase: str, info: dict) -> None:
        if info.get("generation") != 2:
            return
        now = time.perf_counter()
        if phase == "start":
            self._started = now
        elif self._started is not None:
            ms = (now - self._started) * 1000.0
            with self._lock:
                self.count += 1
                self.last_ms = ms
                self.max_ms = max(self.max_ms, ms)
            self._started = None
