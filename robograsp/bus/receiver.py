"""Receiving side of the bus: the newest valid message per key, and who is alive.

zenoh runs subscriber callbacks inline on its own threads, so callbacks here only decode,
validate and store; consumers (control loop, camera rig, dashboard) read the newest value
on their own schedule, so a burst never builds a backlog. A payload that fails decoding
is counted and dropped: a bad message never raises out of a callback.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import zenoh

from robograsp.bus.protocol import BusMessageError

T = TypeVar("T")


@dataclass(frozen=True)
class Received(Generic[T]):
    message: T
    arrived: float  # time.monotonic() on arrival [s]


class _Rate:
    """Arrivals per second over a sliding one-second window."""

    def __init__(self, window: float = 1.0) -> None:
        self.window = window
        self._times: deque[float] = deque()

    def tick(self, now: float) -> None:
        self._times.append(now)
        while self._times and now - self._times[0] > self.window:
            self._times.popleft()

    def rate(self) -> float:
        now = time.monotonic()
        while self._times and now - self._times[0] > self.window:
            self._times.popleft()
        return len(self._times) / self.window


class Inbox(Generic[T]):
    """Subscribes to `key` (may be a wildcard) and keeps the newest message decoded by
    `decode`. `on_message`, if given, runs on zenoh's thread after a valid message and must
    return quickly."""

    def __init__(self, session: zenoh.Session, key: str, decode: Callable[[bytes], T],
                 on_message: Callable[[T], None] | None = None) -> None:
        self.key = key
        self._decode = decode
        self._on_message = on_message
        self._lock = threading.Lock()
        self._latest: Received[T] | None = None
        self._rate = _Rate()
        self.received = 0
        self.rejected = 0
        self.last_error = ""
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        try:
            message = self._decode(sample.payload.to_bytes())
        except (BusMessageError, ValueError, TypeError) as exc:
            with self._lock:
                self.rejected += 1
                self.last_error = str(exc)
            return
        with self._lock:
            self._latest = Received(message, now)
            self.received += 1
            self._rate.tick(now)
        if self._on_message is not None:
            self._on_message(message)

    def latest(self) -> Received[T] | None:
        with self._lock:
            return self._latest

    def age(self) -> float:
        """Seconds since the newest valid message (inf before the first)."""
        latest = self.latest()
        return time.monotonic() - latest.arrived if latest is not None else float("inf")

    def rate(self) -> float:
        with self._lock:
            return self._rate.rate()

    def close(self) -> None:
        self._sub.undeclare()


class Presence:
    """Which liveliness tokens matching `key` (may be a wildcard) are alive now; a token
    disappears when its node undeclares it or its session drops (a killed process)."""

    def __init__(self, session: zenoh.Session, key: str,
                 on_change: Callable[[str, bool], None] | None = None) -> None:
        self.key = key
        self._on_change = on_change
        self._lock = threading.Lock()
        self._alive: set[str] = set()
        self._since: dict[str, float] = {}  # token -> time.monotonic() it (re)appeared
        self.changes = 0
        # history=True: tokens declared before this subscriber are reported too.
        self._sub = session.liveliness().declare_subscriber(key, self._on_sample, history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr)
        alive = sample.kind == zenoh.SampleKind.PUT
        now = time.monotonic()
        with self._lock:
            if alive:
                if name not in self._alive:
                    self._since[name] = now
                self._alive.add(name)
            else:
                self._alive.discard(name)
                self._since.pop(name, None)
            self.changes += 1
        if self._on_change is not None:
            self._on_change(name, alive)

    def alive(self, key: str | None = None) -> bool:
        with self._lock:
            return key in self._alive if key is not None else bool(self._alive)

    def since(self, key: str) -> float | None:
        """When (time.monotonic()) the token `key` appeared, or None while it is not alive:
        what a node said before that came from an earlier life of it."""
        with self._lock:
            return self._since.get(key) if key in self._alive else None

    def alive_keys(self) -> set[str]:
        with self._lock:
            return set(self._alive)

    def close(self) -> None:
        self._sub.undeclare()
