"""The labelling page (`robograsp detector label-ui`, loopback, no token) under the same
browser rules: a foreign page cannot write or erase labels, nor read frames under a
rebinding name; the page's own same-origin JSON writes still land."""

from __future__ import annotations

import json
from pathlib import Path

import aiohttp
import pytest

from robograsp.collect import CollectConfig, collect
from robograsp.detection.label_ui import HOST, LabelSession, LabelUIConfig, make_app
from teleop_app.server.background import BackgroundServer
from tests.teleop_app.conftest import free_port, run_async


async def _call(method: str, url: str, headers: dict[str, str],
                body: object | None = None) -> int:
    data = json.dumps(body).encode() if body is not None else None
    async with aiohttp.ClientSession() as s:
        async with s.request(method, url, headers=headers, data=data) as r:
            return r.status


def test_label_writes_need_the_page_s_own_origin_and_json(tmp_path: Path) -> None:
    collect(CollectConfig(task="pick_big", episodes=1, out=tmp_path / "eps", seed=5),
            progress=False)
    out = tmp_path / "yolo"
    session = LabelSession(LabelUIConfig(dirs=(tmp_path / "eps",), out=out, frames=2))
    port = free_port()
    server = BackgroundServer("label-ui-test", lambda: make_app(session), HOST, port)
    server.start()
    base = f"http://127.0.0.1:{port}"
    box = {"boxes": [[0, 0.5, 0.5, 0.2, 0.2]]}
    try:
        before = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
        attacks = [
            {"Content-Type": "text/plain", "Origin": "http://evil.example"},
            {"Content-Type": "text/plain"},  # a no-cors fetch with its Origin stripped
            {"Content-Type": "application/json", "Origin": "http://evil.example"},
            {"Content-Type": "application/json", "Origin": f"http://localhost:{free_port()}"},
            {"Content-Type": "application/json", "Host": "attacker.example"},
        ]
        for headers in attacks:
            assert run_async(_call("PUT", f"{base}/api/labels/0", headers, box)) == 403
            assert run_async(_call("PUT", f"{base}/api/labels/1", headers,
                                   {"skip": True})) == 403
        for path in ("/", "/api/state", "/api/frame/0.jpg"):
            assert run_async(_call("GET", base + path, {"Host": "attacker.example"})) == 403
        after = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
        assert after == before, "a refused request changed the labels on disk"
        own = {"Content-Type": "application/json", "Origin": base}
        assert run_async(_call("PUT", f"{base}/api/labels/0", own, box)) == 200
        assert session.boxes(0) == [pytest.approx(b) for b in box["boxes"]]
    finally:
        server.stop()
