"""An arm node: any arm driver on one side, the bus protocol on the other.

The node subscribes to ArmCommand, applies each valid command at once (on zenoh's thread:
a driver's `command` must return quickly), publishes ArmState at its own fixed rate, and
holds a liveliness token so the app knows the arm is there. Its watchdog holds the arm
where it is when commands stop arriving for `command_timeout`: an app that crashed, hung
or lost the network never leaves the arm tracking a stale target.

A driver for a new arm implements ArmDriver (robograsp/hardware/arm.py; docs/robots.md);
the app's side of this adapter is RemoteArm (remote_arm.py).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import zenoh

from robograsp.bus.protocol import ArmCommand, ArmState, Keys
from robograsp.bus.receiver import Inbox
from robograsp.errors import ConfigError, RoboGraspError
from robograsp.hardware.arm import ArmDriver

WATCHDOG_FAULT = "watchdog_hold"


@dataclass(frozen=True)
class ArmNodeConfig:
    """arm: the arm's name on the bus; state_hz: ArmState rate [Hz]; command_timeout:
    watchdog, hold after this long without a valid command [s]."""

    arm: str
    state_hz: float = 100.0
    command_timeout: float = 0.25

    def __post_init__(self) -> None:
        if not 1.0 <= self.state_hz <= 1000.0:
            raise ConfigError(f"--rate must be 1..1000 Hz, got {self.state_hz}")
        if not 0.01 <= self.command_timeout <= 10.0:
            raise ConfigError(f"--command-timeout must be 0.01..10 s, got "
                              f"{self.command_timeout}")


class ArmNode:
    """Runs one driver on the bus until stop(). `after_state` (optional) runs on the node's
    thread after each state publication, for extra node-specific messages (the sim world)."""

    def __init__(self, session: zenoh.Session, keys: Keys, driver: ArmDriver,
                 config: ArmNodeConfig,
                 after_state: Callable[[], None] | None = None) -> None:
        self.session = session
        self.keys = keys
        self.driver = driver
        self.config = config
        self.after_state = after_state
        self._lock = threading.Lock()
        self._last_command = -float("inf")  # time.monotonic() of the last applied command
        self._command_seq = -1
        self.holding = True
        self.applied = 0
        self.refused = 0  # valid messages the driver refused (e.g. outside joint limits)
        self.published = 0
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._inbox: Inbox[ArmCommand] | None = None
        self._token: zenoh.LivelinessToken | None = None
        self._publisher: zenoh.Publisher | None = None

    @property
    def rejected(self) -> int:
        """Malformed or wrong-version command payloads, counted and dropped."""
        return self._inbox.rejected if self._inbox is not None else 0

    def start(self) -> None:
        self.driver.start()
        self._publisher = self.session.declare_publisher(self.keys.arm_state(self.config.arm))
        n = self.driver.n_joints
        self._inbox = Inbox(self.session, self.keys.arm_command(self.config.arm),
                            lambda raw: ArmCommand.decode(raw, n), self._apply)
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="arm-node", daemon=True)
        self._thread.start()
        # Declared last: the app treats the token as "ready for commands".
        self._token = self.session.liveliness().declare_token(
            self.keys.arm_alive(self.config.arm))

    def stop(self) -> None:
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._inbox is not None:
            self._inbox.close()
            self._inbox = None
        self.driver.stop()

    def _apply(self, cmd: ArmCommand) -> None:
        with self._lock:
            try:
                self.driver.command(cmd.q, cmd.gripper)
            except RoboGraspError:
                self.refused += 1
                return
            self._last_command = time.monotonic()
            self._command_seq = cmd.seq
            self.holding = False
            self.applied += 1

    def _watchdog(self, now: float) -> None:
        with self._lock:
            if not self.holding and now - self._last_command > self.config.command_timeout:
                self.driver.hold()
                self.holding = True

    def _run(self) -> None:
        publisher = self._publisher
        if publisher is None:  # start() declares it before starting this thread
            return
        period = 1.0 / self.config.state_hz
        next_t = time.monotonic()
        seq = 0
        while self._running.is_set():
            now = time.monotonic()
            self._watchdog(now)
            reading = self.driver.read()
            faults = reading.faults + ((WATCHDOG_FAULT,) if self.holding else ())
            state = ArmState(q=np.asarray(reading.q), gripper=float(reading.gripper), seq=seq,
                             stamp=time.time(), command_seq=self._command_seq, faults=faults)
            publisher.put(state.encode())
            self.published += 1
            seq += 1
            if self.after_state is not None:
                self.after_state()
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()  # fell behind: skip slots, never burst
