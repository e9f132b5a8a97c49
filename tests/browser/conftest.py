"""Fixtures for the browser tests: a running TeleopApp on the twin and headless Chromium.

The headset page is driven by IWER (Meta's WebXR emulator, npm `iwer`), installed in this
folder with `npm ci` (see package.json); the tests skip when node_modules is absent or
Chromium / Playwright are missing. Nothing in the app is mocked: the pose stream goes over
the real WebSocket into the real control loop, and the arm is the MuJoCo twin.
"""

from __future__ import annotations

import json
import socket
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.chromium import CHROMIUM, CHROMIUM_ARGS, missing  # noqa: F401  (shared)

HERE = Path(__file__).resolve().parent
IWER_JS = HERE / "node_modules" / "iwer" / "build" / "iwer.min.js"


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _two_free_ports() -> tuple[int, int]:
    a = _free_port()
    b = _free_port()
    while b == a:
        b = _free_port()
    return a, b


LAN_TOKEN = "lan-mode-token-0123456789"


class RunningApp:
    """A started TeleopApp plus helpers to read its /api/status. The URLs always name
    127.0.0.1: tests reach loopback only, even when the app listens on 0.0.0.0."""

    def __init__(self, app: Any, out: Path) -> None:
        self.app = app
        self.out = out
        self.xr_port = app.cfg.xr_port
        suffix = app.policy.url_suffix()
        scheme = "https" if app.xr_server.ssl_context else "http"
        self.urls = {"dashboard": f"http://127.0.0.1:{app.cfg.port}/{suffix}",
                     "headset": f"{scheme}://127.0.0.1:{self.xr_port}/{suffix}",
                     "keyboard": f"{scheme}://127.0.0.1:{self.xr_port}/keyboard{suffix}"}
        self.dashboard_url = self.urls["dashboard"]
        self.headset_url = self.urls["headset"]
        self.keyboard_url = self.urls["keyboard"]
        self.status_url = f"http://127.0.0.1:{self.xr_port}/api/status{suffix}"

    def status(self) -> dict[str, Any]:
        with urllib.request.urlopen(self.status_url, timeout=5.0) as r:
            data: dict[str, Any] = json.load(r)
            return data

    def wait_for(self, predicate: Callable[[dict[str, Any]], bool], timeout: float = 10.0,
                 what: str = "condition", interval: float = 0.05) -> dict[str, Any]:
        """Poll /api/status until predicate(status) holds; fail with the last status."""
        deadline = time.monotonic() + timeout
        s = self.status()
        while not predicate(s):
            if time.monotonic() > deadline:
                pytest.fail(f"timed out after {timeout} s waiting for {what}; last status: {s}")
            time.sleep(interval)
            s = self.status()
        return s


@pytest.fixture
def teleop_app(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[RunningApp]:
    """The app on loopback with no token; parametrised "lan-token" (indirect=True): bound
    to 0.0.0.0 with a token, as a lab runs it for a headset on the LAN; "fps30": cameras
    at 30 Hz; "goods": the prompted PickGoods task."""
    from teleop_app.app import TeleopApp
    from teleop_app.config import AppConfig
    from teleop_app.teleop.safety import SafetyConfig

    mode = getattr(request, "param", "loopback")
    lan = {"host": "0.0.0.0", "token": LAN_TOKEN} if mode == "lan-token" else {}
    if mode == "fps30":  # cameras at 30 Hz (the headset panels' rate follows them)
        lan = {"fps": 30.0}
    task = "pick_goods" if mode == "goods" else "pick_big"  # "goods": the prompted task
    port, xr_port = _two_free_ports()
    # The emulated headset draws in software: on a loaded 2-core machine its pose stream can
    # pause for more than the 0.2 s watchdog, which lets go of the clutch mid-test (as it
    # should). These tests are about what the page does, so the watchdog waits 1 s here;
    # the 0.2 s watchdog itself is tested on the WebSocket (tests/teleop_app).
    cfg = AppConfig(sim=True, task=task, xr_http=True, port=port, xr_port=xr_port,
                    out=tmp_path / "rec", cert_dir=tmp_path / "certs",
                    safety=SafetyConfig(stale_after=1.0), **lan)
    app = TeleopApp(cfg)
    try:
        app.start()
    except BaseException:
        app.stop()
        raise
    try:
        yield RunningApp(app, cfg.out)
    finally:
        app.stop()


@pytest.fixture
def iwer_js() -> str:
    if not (HERE / "node_modules").is_dir():
        missing(f"IWER not installed: {HERE / 'node_modules'} is absent; "
                 f"run `npm ci --prefix {HERE}`")
    # node_modules present but no IWER build: a broken install, not a reason to skip.
    assert IWER_JS.exists(), f"{IWER_JS} is missing; re-run `npm ci` in {HERE}"
    return IWER_JS.read_text(encoding="utf-8")
