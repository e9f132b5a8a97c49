"""A liveness counter shared between the episode-writer child and the app, and the watch a
request keeps on it.

The child bumps a 64-bit counter in a small shared file mapping every `BEAT_S` seconds
from a thread of its own; the app reads it without any message or lock. A counter that
stops moving while a request is outstanding means the child is not running at all
(SIGSTOP, a frozen cgroup, a swapped-out or wedged process), as opposed to working
slowly: a long save keeps beating. Reading it never blocks, so the app can watch a
child that has stopped answering.

The mapping is an unlinked temporary file (an fd passed to the child), not a pipe: a
counter has no backlog that a stopped reader could fill, and no message to get out of
order with the replies on the request pipe.

A request must not block in the kernel either: one step's raw images (~0.5 MB) are more
than a socket buffer holds, so `send` to a stopped child would hang in write(2) for good.
`send_watched` writes without blocking and checks the `Watch` whenever the pipe is full.
"""

from __future__ import annotations

import mmap
import os
import select
import struct
import tempfile
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from multiprocessing.reduction import ForkingPickler
from typing import Any

BEAT_S = 0.1  # [s] between two beats of the child
STALL_S = 2.0  # [s] without a beat during a request: the child is stalled
STALL_KILL_S = 30.0  # [s] without a beat: given up on
POLL_S = 0.05  # [s] how often a waiting request looks at the counter
StallHandler = Callable[[str], None]
_FORMAT = "<Q"
_SIZE = struct.calcsize(_FORMAT)


class Heartbeat:
    """The app's side: `fd` goes to the child (pass_fds), `count` reads its last beat."""

    def __init__(self) -> None:
        with tempfile.TemporaryFile() as f:
            f.truncate(_SIZE)
            self.fd = os.dup(f.fileno())  # kept open for the child until `close_fd`
            self._map = mmap.mmap(f.fileno(), _SIZE)

    @property
    def count(self) -> int:
        """Beats so far (0 until the child's first one)."""
        return int(struct.unpack_from(_FORMAT, self._map, 0)[0])

    def close_fd(self) -> None:
        """Our copy of the child's fd (the mapping stays readable)."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def start_beating(fd: int) -> None:
    """The child's side: bump the counter behind `fd` forever, on a daemon thread."""
    shared = mmap.mmap(fd, _SIZE)
    os.close(fd)

    def beat() -> None:
        n = 0
        while True:
            n += 1
            struct.pack_into(_FORMAT, shared, 0, n)
            time.sleep(BEAT_S)

    threading.Thread(target=beat, name="heartbeat", daemon=True).start()


class Watch:
    """One request's wait on the child: a time limit for the whole request, STALL_KILL_S
    without a beat, and one call of `on_stall` after STALL_S without one. Before the
    child's first beat (it is still importing) only the limit applies."""

    def __init__(self, beats: Heartbeat, op: str, limit: float,
                 on_stall: StallHandler | None) -> None:
        self._beats, self._op, self._limit, self._on_stall = beats, op, limit, on_stall
        self._start = time.monotonic()
        self._beat = beats.count
        self._reported = False
        self.moved_at: float | None = self._start if self._beat else None  # last beat seen

    def check(self) -> None:
        now = time.monotonic()
        if self._beats.count != self._beat:
            self._beat, self.moved_at = self._beats.count, now
        if now - self._start > self._limit:
            raise TimeoutError(f"no reply in {self._limit:.0f} s")
        if self.moved_at is None:
            return
        still = now - self.moved_at
        if still > STALL_KILL_S:
            raise TimeoutError(f"no sign of life for {still:.0f} s")
        if still >= STALL_S and not self._reported and self._on_stall is not None:
            self._reported = True
            self._on_stall(f"the episode writer process stopped responding (no sign of "
                           f"life for {still:.1f} s during {self._op})")


def send_watched(conn: Connection, obj: Any, watch: Watch) -> None:
    """`conn.send(obj)` (the same bytes on the wire), never blocked in write(2)."""
    buf = bytes(ForkingPickler.dumps(obj))
    n = len(buf)
    header = struct.pack("!i", n) if n <= 0x7FFFFFFF else struct.pack("!iQ", -1, n)
    view = memoryview(header + buf)
    fd = conn.fileno()
    os.set_blocking(fd, False)  # our end only; Connection.recv needs it blocking again
    try:
        while view:
            try:
                view = view[os.write(fd, view):]
            except BlockingIOError:
                select.select([], [fd], [], POLL_S)
                watch.check()
    finally:
        os.set_blocking(fd, True)


def recv_watched(conn: Connection, watch: Watch) -> Any:
    while not conn.poll(POLL_S):
        watch.check()
    return conn.recv()
