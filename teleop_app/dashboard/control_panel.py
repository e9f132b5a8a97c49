"""The dashboard side of the operator seat (teleop_app/teleop/operator.py).

Each browser tab is its own client with its own "Control" folder (viser per-client GUI):
who controls the robot, a "Take control" button and a "Release control" button (the seat
is free again, e.g. for the headset on the bus, whose operator cannot click here). The
dashboard's motion callbacks go through `allows(event)`: a watcher's drag or click is
undone and answered with a notification instead of moving anything. A tab that loses the
seat gets a notification naming who took it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import viser

from teleop_app.teleop.operator import Client, OperatorSeat


def client_key(viser_client_id: int) -> str:
    return f"dashboard-{viser_client_id}"


class ControlPanel:
    def __init__(self, server: viser.ViserServer, seat: OperatorSeat) -> None:
        self.server, self.seat = server, seat
        self._tabs: dict[str, tuple[viser.ClientHandle, Any, Any, Any]] = {}
        self._lock = threading.Lock()
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def _connect(self, client: viser.ClientHandle) -> None:
        key = client_key(client.client_id)

        def lost(message: str) -> None:
            client.add_notification("Control taken", message, color="red",
                                    auto_close_seconds=10.0)

        self.seat.connect(Client(key, f"dashboard {client.client_id}"), notify=lost)
        with client.gui.add_folder("Control", order=-1.0):
            md = client.gui.add_markdown(self._text(key))
            take = client.gui.add_button("Take control", icon="steering-wheel")
            release = client.gui.add_button("Release control", icon="hand-stop",
                                            disabled=True)
        take.on_click(lambda _: self.take(key))
        release.on_click(lambda _: self.release(key))
        with self._lock:
            self._tabs[key] = (client, md, take, release)

    def _disconnect(self, client: viser.ClientHandle) -> None:
        key = client_key(client.client_id)
        self.seat.disconnect(key)
        with self._lock:
            self._tabs.pop(key, None)

    def take(self, key: str) -> None:
        self.seat.take(key)
        self.update()

    def release(self, key: str) -> None:
        self.seat.release(key)
        self.update()

    def _text(self, key: str) -> str:
        view = self.seat.view(key)
        if view["you"]:
            return "**You control the robot.**"
        if view["operator"] is None:
            return "Nobody controls the robot: your first move takes control."
        return (f"**Watching**: {view['operator']} controls the robot. "
                "*Take control* to drive from here.")

    def update(self) -> None:
        """Refresh every tab's line and button (the dashboard's status thread, ~5 Hz)."""
        with self._lock:
            tabs = list(self._tabs.items())
        for key, (_, md, take, release) in tabs:
            text = self._text(key)
            if md.content != text:
                md.content = text
            mine = self.seat.is_operator(key)
            take.disabled, release.disabled = mine, not mine

    def allows(self, event: viser.GuiEvent | viser.TransformControlsEvent) -> bool:
        """May this dashboard event move the robot? Events the app raises itself (a value
        set from Python, client None) always may; a watcher is told why not."""
        if event.client_id is None:
            return True
        if self.seat.allows(client_key(event.client_id)):
            return True
        if event.client is not None:
            op = self.seat.operator
            event.client.add_notification(
                "Watching", f"{op.label if op else 'another client'} controls the robot; "
                "press Take control first.", color="yellow", auto_close_seconds=5.0)
        return False

    def gated(self, action: Callable[[], object],
              refused: Callable[[], object] | None = None) -> Callable[[Any], None]:
        """A GUI callback that runs `action` only for the operator; for anyone else it runs
        `refused` (e.g. put a shared dropdown back to what is in force)."""
        def callback(event: Any) -> None:
            if self.allows(event):
                action()
            elif refused is not None:
                refused()
        return callback
