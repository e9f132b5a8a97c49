"""A running teleop app on the twin, on free ports (no browser, no dashboard)."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from teleop_app.app import TeleopApp
from teleop_app.config import AppConfig


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_app(tmp_path: Path, **overrides: object) -> TeleopApp:
    cfg = AppConfig(**{"sim": True, "task": "pick_big", "xr_http": True, "port": free_port(),
                       "xr_port": free_port(), "out": tmp_path / "rec",
                       "cert_dir": tmp_path / "certs", **overrides})
    app = TeleopApp(cfg)
    app.start(dashboard=False)
    return app


@pytest.fixture
def app(tmp_path: Path) -> Iterator[TeleopApp]:
    running = start_app(tmp_path)
    yield running
    running.stop()
