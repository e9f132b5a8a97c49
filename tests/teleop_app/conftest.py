"""A running teleop app on the twin, on free ports (no browser, no dashboard)."""

from __future__ import annotations

import asyncio
import socket
import threading
from collections.abc import Coroutine, Iterator
from pathlib import Path
from typing import Any, TypeVar

import pytest

from teleop_app.app import TeleopApp
from teleop_app.config import AppConfig

T = TypeVar("T")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_app(tmp_path: Path, dashboard: bool = False, **overrides: object) -> TeleopApp:
    """dashboard: also start viser behind its proxy (what a browser reaches on `port`)."""
    cfg = AppConfig(**{"sim": True, "task": "pick_big", "xr_http": True, "port": free_port(),
                       "xr_port": free_port(), "out": tmp_path / "rec",
                       "cert_dir": tmp_path / "certs", **overrides})
    app = TeleopApp(cfg)
    try:
        app.start(dashboard=dashboard)
    except BaseException:
        app.stop()
        raise
    return app


def train_quick_policy(root: Path, task: str = "pick_big", target: str | None = None,
                       **policy: Any) -> Path:
    """A RoboGrasp policy trained for a few steps on three expert demos of `task`, in `root`
    (it need not be good: the tests using it are about what a policy run looks like);
    `policy`: PolicyConfig fields to change from the quick preset's."""
    from dataclasses import replace

    from robograsp.collect import CollectConfig, collect
    from robograsp.policies.config import preset
    from robograsp.policies.train import train_policy

    collect(CollectConfig(task=task, target=target, episodes=3, out=root / "episodes", seed=3),
            progress=False)
    p = preset("quick", "robograsp")
    train_policy([root / "episodes"], replace(p.policy, **policy),
                 replace(p.train, steps=12, checkpoint_every=12, num_threads=1),
                 root / "run", progress=False)
    return root / "run"


@pytest.fixture
def app(tmp_path: Path) -> Iterator[TeleopApp]:
    running = start_app(tmp_path)
    yield running
    running.stop()


def run_async(coro: Coroutine[Any, Any, T]) -> T:
    """asyncio.run on a fresh thread: the session-scoped Playwright fixture of the browser
    tests keeps an event loop running on the main thread, where asyncio.run refuses."""
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["result"] = asyncio.run(coro)
        except BaseException as exc:  # noqa: BLE001 - re-raised on the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=target)
    thread.start()
    thread.join()
    if "error" in box:
        raise box["error"]
    return box["result"]
