"""Fixtures for the browser tests: a running TeleopApp on the twin and headless Chromium.

The headset page is driven by IWER (Meta's WebXR emulator, npm `iwer`), installed in this
folder with `npm ci` (see package.json); the tests skip when node_modules is absent or
Chromium / Playwright are missing. Nothing in the app is mocked: the pose stream goes over
the real WebSocket into the real control loop, and the arm is the MuJoCo twin.
"""

from __future__ import annotations

import os

import json
import socket
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

HERE = Path(__file__).resolve().parent
IWER_JS = HERE / "node_modules" / "iwer" / "build" / "iwer.min.js"
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking"]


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


class RunningApp:
    """A started TeleopApp plus helpers to read its /api/status."""

    def __init__(self, app: Any, out: Path) -> None:
        self.app = app
        self.out = out
        self.xr_port = app.cfg.xr_port
        self.urls = app.urls()
        self.dashboard_url = self.urls["dashboard"]
        self.headset_url = self.urls["headset"]
        self.status_url = f"http://127.0.0.1:{self.xr_port}/api/status"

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
def teleop_app(tmp_path: Path) -> Iterator[RunningApp]:
    from teleop_app.app import TeleopApp
    from teleop_app.config import AppConfig

    port, xr_port = _two_free_ports()
    cfg = AppConfig(sim=True, task="pick_big", xr_http=True, port=port, xr_port=xr_port,
                    out=tmp_path / "rec", cert_dir=tmp_path / "certs")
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


def _missing(reason: str) -> None:
    """Skip on a developer machine; fail in CI (.ci/run sets ROBOGRASP_REQUIRE_BROWSER=1),
    where a silently skipped browser test would hide a broken dashboard."""
    if os.environ.get("ROBOGRASP_REQUIRE_BROWSER") == "1":
        pytest.fail(reason)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="playwright (python) is not installed")
    if not CHROMIUM.exists():
        _missing(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def iwer_js() -> str:
    if not (HERE / "node_modules").is_dir():
        _missing(f"IWER not installed: {HERE / 'node_modules'} is absent; "
                 f"run `npm ci --prefix {HERE}`")
    # node_modules present but no IWER build: a broken install, not a reason to skip.
    assert IWER_JS.exists(), f"{IWER_JS} is missing; re-run `npm ci` in {HERE}"
    return IWER_JS.read_text(encoding="utf-8")
