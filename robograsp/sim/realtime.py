"""The twin in real time: the one physics loop, shared by the app's in-process robot
(teleop_app/devices/, through robograsp/hardware/sim_arm.py) and the twin arm node.

A thread steps the twin in chunks of `chunk` seconds to keep simulated time level with the
wall clock (never catching up more than MAX_LAG after a stall). Readers (the cameras, the
3D view, state reads) take `lock` for one copy; the physics thread holds it for one chunk.
Commands never take it: `command` validates the target in the caller and leaves it in a
slot that the physics thread applies before its next chunk, as a real arm's controller
picks up its newest setpoint. A normal-priority thread preempted while holding the lock
(a browser, say) therefore cannot stall a real-time control loop (priority inversion;
docs/reliability.md).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from robograsp.errors import ConfigError
from robograsp.geometry import FloatArray
from robograsp.sim.twin import Twin

MAX_LAG = 0.25  # [s]: never try to catch up more than this after a stall


class RealtimeTwin:
    def __init__(self, twin: Twin, chunk: float) -> None:
        if not 0.0 < chunk <= 0.05:
            raise ConfigError(f"physics chunk must be in (0, 0.05] s, got {chunk}")
        self.lock = threading.RLock()
        self._twin = twin
        self.chunk = chunk
        # (q, gripper) for the physics thread to apply; replaced whole, never mutated, so
        # a plain attribute store is the hand-off (atomic under the GIL).
        self._pending: tuple[FloatArray, float] | None = None
        self._last_gripper = 0.0
        self._restart = True  # the clock (re)starts at the next chunk
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self.realtime_factor = 0.0

    # --- the scene ----------------------------------------------------------------------
    @property
    def twin(self) -> Twin:
        return self._twin

    def replace(self, twin: Twin | None = None) -> None:
        """Call under `lock` after resetting the twin in place, or with a new twin (a new
        task or target): the clock restarts and an old target is dropped, so it cannot
        pull the arm off its new home."""
        if twin is not None:
            self._twin = twin
        self._pending = None
        self._restart = True

    # --- commands -----------------------------------------------------------------------
    def command(self, q: FloatArray, gripper: float) -> None:
        """Validated here, so a bad target raises in the caller; applied by the physics
        thread before its next chunk, which is when it would first act anyway."""
        target = np.array(q, dtype=np.float64)  # a copy: the caller may reuse its array
        n = len(self._twin.robot.arm_joints)
        if target.shape != (n,) or not np.all(np.isfinite(target)):
            raise ConfigError(f"arm command must be {n} finite values, got {target}")
        if not np.isfinite(gripper):
            raise ConfigError(f"gripper command must be finite, got {gripper}")
        self._last_gripper = float(gripper)
        self._pending = (target, float(gripper))

    @property
    def gripper_command(self) -> float:
        """The last gripper command (not the measured closure: a gripper squeezing an
        object measures less than closed, and commanding that would drop it)."""
        return self._last_gripper

    # --- the loop -----------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self._running.is_set()

    def start(self) -> None:
        if self._running.is_set():
            return
        self._restart = True
        self._running.set()
        self._thread = threading.Thread(target=self._physics, name="twin-physics",
                                        daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def _physics(self) -> None:
        start_wall = start_sim = 0.0
        while self._running.is_set():
            with self.lock:
                twin = self._twin
                if self._restart or twin.time < start_sim - 1e-9:
                    self._restart = False
                    start_wall, start_sim = time.monotonic(), twin.time
                behind = (time.monotonic() - start_wall) - (twin.time - start_sim)
                if behind > MAX_LAG:
                    start_wall += behind - MAX_LAG
                if behind > 0:
                    pending = self._pending
                    if pending is not None:  # the newest target, re-applied: never lost
                        twin.command(*pending)
                    twin.step(self.chunk)
                elapsed = time.monotonic() - start_wall
                self.realtime_factor = (twin.time - start_sim) / elapsed if elapsed > 0 else 0
            if behind <= 0:
                time.sleep(min(-behind, self.chunk))
