"""The app's status row shows the save count and the saved file from one moment: what the
dashboard's "Saved (N)" list and every client that opens "the episode just saved" read."""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

from teleop_app.app import TeleopApp


def test_a_save_count_always_comes_with_its_own_file(app: TeleopApp) -> None:
    """A status polled without pause while episodes are saved: each count is shown with
    one path, the newest episode's. The two were once read apart, and a status taken
    mid-save showed the new count beside the previous path (None after the first save:
    a dashboard test reading the file found none, on a loaded run of 2026-12-24)."""
    seen: dict[int, set[Any]] = {}
    done = threading.Event()

    def poll() -> None:
        while not done.is_set():
            s = app.status()
            seen.setdefault(s["episodes_saved"], set()).add(s["last_saved"])

    # Three pollers, switching threads every few microseconds: a status read is interrupted
    # as often as on a loaded machine, where the app's many threads wait on one GIL.
    pollers = [threading.Thread(target=poll, daemon=True) for _ in range(3)]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    for poller in pollers:
        poller.start()
    saved = []
    try:
        for _ in range(8):
            app.start_recording()
            deadline = time.monotonic() + 10
            while app.status()["frames"] < 2 and time.monotonic() < deadline:
                time.sleep(0.02)
            path = app.stop_and_save("failure")
            assert path is not None, app.message
            saved.append(str(path))
    finally:
        done.set()
        for poller in pollers:
            poller.join(5)
        sys.setswitchinterval(interval)
    assert seen.get(0, {None}) == {None}, seen[0]
    for count, path in enumerate(saved, start=1):
        assert seen.get(count, {path}) == {path}, (
            f"with {count} saved the status showed {seen[count]}, not just {path}")
