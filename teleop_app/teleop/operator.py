"""Who controls the robot: one operator at a time, everyone else watches.

Every headset page, keyboard page and dashboard tab is a *client*. Motion input (XR frames,
keys, the gizmo, the gripper slider, calibration, scene resets, starting a policy run) is
obeyed only from the operator; from anyone else it is dropped and counted. The seat is
claimed by the first client that sends motion input while it is free, and freed when the
operator disconnects. While it is held, taking it is explicit (a "Take control" button on
the page and the dashboard) and the operator who loses it is told at once, by whom.

Recording buttons on the dashboard stay open to every client: in a real session one person
is in the headset and another runs the recording at the laptop. Stopping a policy run is
open to everyone too: making the arm hold is never something to refuse.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

Notify = Callable[[str], None]


@dataclass(frozen=True)
class Client:
    """id: unique per connection ("ws-3", "dashboard-7"); label: what people are shown."""

    id: str
    label: str


@dataclass(frozen=True)
class SeatChange:
    """The last hand-over: who had it, who took it, when (time.monotonic())."""

    previous: str | None
    current: str
    at: float


class OperatorSeat:
    """The single operator seat. Thread-safe: XR server, viser and the control loop use it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._clients: dict[str, Client] = {}
        self._notify: dict[str, Notify] = {}
        self._operator: str | None = None
        self.last_change: SeatChange | None = None
        self.ignored = 0  # motion inputs dropped because they came from a watcher

    def connect(self, client: Client, notify: Notify | None = None) -> None:
        """notify: called with a one-line message when this client loses the seat."""
        with self._lock:
            self._clients[client.id] = client
            if notify is not None:
                self._notify[client.id] = notify

    def disconnect(self, client_id: str) -> None:
        with self._lock:
            self._clients.pop(client_id, None)
            self._notify.pop(client_id, None)
            if self._operator == client_id:
                self._operator = None

    def allows(self, client_id: str) -> bool:
        """May this client's motion input act now? Claims a free seat; counts refusals."""
        with self._lock:
            if self._operator is None and client_id in self._clients:
                self._set(client_id)
            if self._operator == client_id:
                return True
            self.ignored += 1
            return False

    def take(self, client_id: str) -> str | None:
        """Explicit take-over; returns the label of the operator who lost the seat (None if
        it was free or already this client's). That operator is notified."""
        with self._lock:
            if client_id not in self._clients or self._operator == client_id:
                return None
            previous = self._operator
            self._set(client_id)
            label = self._clients[client_id].label
            notify = self._notify.get(previous) if previous is not None else None
            lost = self._clients[previous].label if previous in self._clients else None
        if notify is not None:
            notify(f"{label} took control of the robot; you are watching now")
        return lost

    def release(self, client_id: str) -> None:
        """The operator gives the seat up (it is free for the next client's input)."""
        with self._lock:
            if self._operator == client_id:
                self._operator = None

    def _set(self, client_id: str) -> None:
        self.last_change = SeatChange(self._operator, client_id, time.monotonic())
        self._operator = client_id

    def is_operator(self, client_id: str) -> bool:
        with self._lock:
            return self._operator == client_id

    @property
    def operator(self) -> Client | None:
        with self._lock:
            return self._clients.get(self._operator) if self._operator else None

    def view(self, client_id: str | None = None) -> dict[str, object]:
        """For /api/status (client_id None) or one client's own status (`you`, `taken_by`:
        who took the seat from this client, if that was the last change)."""
        with self._lock:
            op = self._clients.get(self._operator) if self._operator else None
            out: dict[str, object] = {
                "operator": op.label if op else None, "clients": len(self._clients),
                "ignored_inputs": self.ignored}
            if client_id is not None:
                change = self.last_change
                out["you"] = self._operator == client_id
                taker = (self._clients.get(change.current) if change is not None
                         and change.previous == client_id else None)
                out["taken_by"] = taker.label if taker and self._operator != client_id else None
            return out
