"""Shared-memory slots between the app and its control-loop process.

All slots live in one memfd that both processes map. Each slot is a fixed row of float64
with one writer, guarded by a sequence lock: the writer makes the counter odd, writes,
makes it even; a reader copies and retries if the counter moved or was odd. Neither side
ever waits for the other, so a stalled app cannot stall the loop (the loop sees a stale
stamp instead, which its watchdogs act on). Python cannot issue memory barriers: x86 keeps
the stores in program order, a weakly ordered CPU (ARM) need not, so each row also carries
a CRC of its values and a copy that does not match it is retried too.

The layouts below are the contract between teleop_app/control/process.py and its child.
"""

from __future__ import annotations

import mmap
import os
import threading
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from robograsp.geometry import FloatArray

READ_TRIES = 100


class Slot:
    """One row of `size` float64 at `offset` [bytes] in a shared buffer."""

    def __init__(self, buffer: Any, offset: int, size: int) -> None:
        self.size = size
        # [0] sequence counter, [1 : size + 1] the values, [size + 1] their CRC-32
        self._a = np.frombuffer(buffer, dtype=np.float64, count=size + 2, offset=offset)
        self._writing = threading.Lock()  # one writer at a time within a process

    def write(self, values: FloatArray) -> None:
        row = np.asarray(values, dtype=np.float64)
        crc = float(zlib.crc32(row.tobytes()))
        a = self._a
        with self._writing:
            a[0] += 1.0  # odd: a write is under way
            a[1:-1] = row
            a[-1] = crc
            a[0] += 1.0

    def read(self) -> FloatArray | None:
        """A consistent copy, or None if nothing was written yet (or the writer kept
        overlapping every try, which a writer at a few hundred Hz never does)."""
        a = self._a
        for _ in range(READ_TRIES):
            before = a[0]
            if before == 0.0:
                return None
            if int(before) % 2 == 0:
                copy = a[1:].copy()
                if a[0] == before and zlib.crc32(copy[:-1].tobytes()) == copy[-1]:
                    return copy[:-1]
        return None

    @property
    def version(self) -> float:
        """Changes on every write (cheap test for news)."""
        return float(self._a[0])


def _bytes(size: int) -> int:
    return 8 * (size + 2)


class SlotTable:
    """Named slots in one anonymous shared file (a memfd), passed to the child as an fd."""

    def __init__(self, fd: int, sizes: dict[str, int]) -> None:
        self.fd = fd
        self.sizes = dict(sizes)
        total = sum(_bytes(n) for n in sizes.values())
        self._map = mmap.mmap(fd, total)
        self.slots: dict[str, Slot] = {}
        offset = 0
        for name, n in sizes.items():
            self.slots[name] = Slot(self._map, offset, n)
            offset += _bytes(n)

    @staticmethod
    def create(sizes: dict[str, int]) -> SlotTable:
        fd = os.memfd_create("robograsp-loop")  # zero-filled: nothing written yet
        os.ftruncate(fd, sum(_bytes(n) for n in sizes.values()))
        return SlotTable(fd, sizes)

    def __getitem__(self, name: str) -> Slot:
        return self.slots[name]

    def close_fd(self) -> None:
        """Once the child has it: the mapping (and the slots) stay valid without it."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


@dataclass(frozen=True)
class Layout:
    """Named fields of a slot: name -> (offset, length)."""

    fields: dict[str, tuple[int, int]]

    @staticmethod
    def of(**lengths: int) -> Layout:
        fields, offset = {}, 0
        for name, n in lengths.items():
            fields[name] = (offset, n)
            offset += n
        return Layout(fields)

    @property
    def size(self) -> int:
        return sum(n for _, n in self.fields.values())

    def pack(self, **values: Any) -> FloatArray:
        row = np.zeros(self.size)
        for name, value in values.items():
            offset, n = self.fields[name]
            row[offset:offset + n] = value
        return row

    def get(self, row: FloatArray, name: str) -> FloatArray:
        offset, n = self.fields[name]
        return row[offset:offset + n]

    def scalar(self, row: FloatArray, name: str) -> float:
        return float(row[self.fields[name][0]])


# The newest frame of the driving hand (app -> loop). source: a number per sending client.
XR = Layout.of(present=1, pos=3, quat=4, squeeze=1, trigger=1, received=1, sent=1,
               source=1)


# The arm's newest state (app -> loop); written: when the app wrote it (its heartbeat).
def arm_state_layout(n_joints: int) -> Layout:
    return Layout.of(ready=1, written=1, stamp=1, gripper=1, ee=7, q=n_joints)


# A joint target (loop -> app); epoch: the resync it was computed after; answers: the
# arrival (time.monotonic()) of the headset pose it is the first to follow, 0 if none.
def arm_command_layout(n_joints: int) -> Layout:
    return Layout.of(epoch=1, written=1, answers=1, gripper=1, q=n_joints)


# A policy run's current action (app -> loop), see control/loop.py Plan.
PLAN = Layout.of(present=1, has_pos=1, pos=3, gripper=1, stamp=1, period=1, generation=1,
                 yaw=1)
# What the loop reports every tick (loop -> app); statistics refresh every few ticks.
STATUS = Layout.of(
    commanded=7, gripper=1, engaged=1, source=1, safety_state=1, rejected_jumps=1,
    ik_error_mm=1, loop_hz=1, latency_ms_p50=1, latency_ms_p99=1, jitter_ms_p99=1,
    tick_ms_p99=1, skipped_slots=1, ticks=1, taken_over=1, pose_ticks=1, written=1)
