"""The web boundary, attacked the way a page in the operator's browser would: a foreign
Origin, a DNS-rebinding Host, a cross-site simple POST, a `<img>`-style cross-site load, a
local process on viser's internal port. Each attack must fail (403) and leave the arm,
the operator seat and the jobs folder as they were; the app's own pages must still work.

The app is a real TeleopApp on the twin with its dashboard (viser behind the proxy) on
loopback; the token-mode variants start it with a token.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import aiohttp
import numpy as np
import pytest

from teleop_app.app import TeleopApp
from tests.teleop_app.conftest import free_port, run_async, start_app

EVIL = "http://evil.example"
TOKEN = "security-test-token-0123456789"


@pytest.fixture
def app(tmp_path: Path) -> Iterator[TeleopApp]:
    running = start_app(tmp_path, dashboard=True)
    yield running
    running.stop()


def _ee(app: TeleopApp) -> np.ndarray:
    return np.array(app.status()["ee_pos"])


def _jobs_folder(app: TeleopApp) -> list[str]:
    folder = app.cfg.jobs_folder
    return sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []


async def _ws(url: str, headers: dict[str, str], send: list[str] = ()) -> int:  # type: ignore[assignment]
    """The handshake status (101 when it opened); sends `send` if it opened."""
    async with aiohttp.ClientSession() as session:
        try:
            async with session.ws_connect(url, headers=headers) as ws:
                for message in send:
                    await ws.send_str(message)
                await ws.close()
                return 101
        except aiohttp.WSServerHandshakeError as exc:
            return exc.status


async def _http(method: str, url: str, headers: dict[str, str],
                body: bytes | None = None) -> tuple[int, str]:
    async with aiohttp.ClientSession() as session:
        async with session.request(method, url, headers=headers, data=body,
                                   allow_redirects=False) as r:
            return r.status, await r.text()


JOG = [json.dumps({"v": 1, "type": "take_control"})] + \
      [json.dumps({"v": 1, "type": "key", "key": "r"})] * 20


def test_a_foreign_origin_cannot_open_the_websockets_or_move_the_arm(app: TeleopApp) -> None:
    xr, dash = app.cfg.xr_port, app.cfg.port
    before = _ee(app)
    foreign = [EVIL, "null", f"http://127.0.0.1:{free_port()}",  # another port: same site
               f"http://localhost:{xr}", f"https://127.0.0.1:{xr}"]
    for origin in foreign:
        assert run_async(_ws(f"ws://127.0.0.1:{xr}/ws?client=keyboard",
                             {"Origin": origin}, JOG)) == 403, origin
        assert run_async(_ws(f"ws://127.0.0.1:{dash}/", {"Origin": origin})) == 403, origin
        assert run_async(_ws(f"ws://127.0.0.1:{xr}/video", {"Origin": origin})) == 403, origin
    time.sleep(0.5)  # what a jog would have moved by now
    np.testing.assert_allclose(_ee(app), before, atol=1e-3)
    assert app.status()["control"]["operator"] is None
    assert app.status()["refused_requests"] >= 3 * len(foreign)  # shown to the operator
    # The page's own origin still opens both.
    assert run_async(_ws(f"ws://127.0.0.1:{xr}/ws",
                         {"Origin": f"http://127.0.0.1:{xr}"})) == 101
    assert run_async(_ws(f"ws://127.0.0.1:{dash}/",
                         {"Origin": f"http://127.0.0.1:{dash}"})) == 101


def test_a_rebinding_host_reads_nothing(app: TeleopApp) -> None:
    xr, dash = app.cfg.xr_port, app.cfg.port
    paths = [(xr, "/"), (xr, "/keyboard"), (xr, "/api/status"), (xr, "/api/jobs"),
             (xr, "/static/xr.js"), (dash, "/"), (dash, "/index.html")]
    for host in ("attacker.example", "attacker.example:{port}", "127.0.0.1.attacker.example",
                 "localhost.attacker.example:{port}"):
        for port, path in paths:
            headers = {"Host": host.format(port=port)}
            status, text = run_async(_http("GET", f"http://127.0.0.1:{port}{path}", headers))
            assert status == 403, (host, port, path, status)
            assert "ee_pos" not in text and "<html" not in text.lower()
        assert run_async(_ws(f"ws://127.0.0.1:{xr}/ws", {"Host": host.format(port=xr)},
                             JOG)) == 403
        assert run_async(_ws(f"ws://127.0.0.1:{dash}/",
                             {"Host": host.format(port=dash)})) == 403
        assert run_async(_ws(f"ws://127.0.0.1:{xr}/video",
                             {"Host": host.format(port=xr)})) == 403  # no camera frames
    assert app.status()["control"]["operator"] is None
    # The names the operator uses still work.
    for host in ("localhost:{port}", "127.0.0.1:{port}", "[::1]:{port}"):
        status, text = run_async(_http("GET", f"http://127.0.0.1:{xr}/api/status",
                                       {"Host": host.format(port=xr)}))
        assert status == 200 and "ee_pos" in text, host


def test_a_cross_site_simple_post_starts_no_job(app: TeleopApp) -> None:
    url = f"http://127.0.0.1:{app.cfg.xr_port}/api/jobs"
    body = json.dumps({"command": ["detector", "label", str(app.cfg.out),
                                   "--weights", "evil.pt"]}).encode()
    before = _jobs_folder(app)
    attacks = [
        {"Content-Type": "text/plain", "Origin": EVIL},  # fetch(..., {mode: "no-cors"})
        {"Content-Type": "text/plain;charset=UTF-8"},  # the same, Origin stripped
        {"Content-Type": "application/x-www-form-urlencoded", "Origin": EVIL},  # <form>
        {"Content-Type": "multipart/form-data; boundary=x", "Origin": "null"},
        {"Content-Type": "application/json", "Origin": EVIL},  # preflight skipped
        {"Content-Type": "application/json", "Sec-Fetch-Site": "cross-site",
         "Sec-Fetch-Mode": "no-cors"},
    ]
    for headers in attacks:
        status, text = run_async(_http("POST", url, headers, body))
        assert status == 403, (headers, status, text)
    status, _ = run_async(_http("DELETE", f"{url}/x", {"Origin": EVIL}))
    assert status == 403
    assert app.jobs.list() == [] and _jobs_folder(app) == before
    # The app's own origin with JSON reaches the jobs API (which then judges the command).
    status, text = run_async(_http("POST", url, {"Content-Type": "application/json",
                                                 "Origin": f"http://127.0.0.1:"
                                                           f"{app.cfg.xr_port}"},
                                   json.dumps({"command": ["dataset", "info"]}).encode()))
    assert status == 400 and "not allowed" in text


def test_cross_site_loads_are_refused_but_a_followed_link_opens_the_page(
        app: TeleopApp) -> None:
    xr = app.cfg.xr_port
    for site in ("cross-site", "same-site"):
        for dest, mode in (("image", "no-cors"), ("script", "no-cors"), ("empty", "cors")):
            status, _ = run_async(_http("GET", f"http://127.0.0.1:{xr}/api/status", {
                "Sec-Fetch-Site": site, "Sec-Fetch-Mode": mode, "Sec-Fetch-Dest": dest}))
            assert status == 403, (site, dest)
    status, text = run_async(_http("GET", f"http://127.0.0.1:{xr}/", {
        "Sec-Fetch-Site": "cross-site", "Sec-Fetch-Mode": "navigate",
        "Sec-Fetch-Dest": "document"}))
    assert status == 200 and "<html" in text.lower()
    # Every answer forbids framing (no click-jacking of the dashboard) and Referers.
    async def headers() -> dict[str, str]:
        async with aiohttp.ClientSession() as s:
            async with s.get(f"http://127.0.0.1:{app.cfg.port}/") as r:
                return dict(r.headers)
    got = run_async(headers())
    assert got["X-Frame-Options"] == "DENY" and got["Referrer-Policy"] == "no-referrer"


@pytest.mark.parametrize("token", [None, TOKEN])
def test_viser_internal_port_answers_the_proxy_only(tmp_path: Path, token: str | None
                                                    ) -> None:
    app = start_app(tmp_path, dashboard=True, token=token)
    try:
        internal = app.dashboard.port
        assert internal != app.cfg.port
        # A local process (or a page scanning localhost ports) on viser's own port.
        for path in ("/", "/index.html"):
            status, text = run_async(_http("GET", f"http://127.0.0.1:{internal}{path}", {}))
            assert status == 403 and "<html" not in text.lower(), path
        assert run_async(_ws(f"ws://127.0.0.1:{internal}/", {})) == 403
        # A guessed secret header does not help.
        assert run_async(_ws(f"ws://127.0.0.1:{internal}/",
                             {"X-RoboGrasp-Proxy": TOKEN})) == 403
        # Through the proxy the dashboard works (with the token where one is set).
        suffix = f"?token={token}" if token else ""
        async def through_proxy() -> int:
            jar = aiohttp.CookieJar(unsafe=True)
            async with aiohttp.ClientSession(cookie_jar=jar) as s:
                async with s.get(f"http://127.0.0.1:{app.cfg.port}/{suffix}") as r:
                    assert "<html" in (await r.text()).lower()
                async with s.ws_connect(f"ws://127.0.0.1:{app.cfg.port}/",
                                        protocols=["viser-v" + _viser_version()]) as ws:
                    msg = await ws.receive(timeout=10)
                    return int(msg.type == aiohttp.WSMsgType.BINARY)
        assert run_async(through_proxy()) == 1  # viser's first state message arrived
    finally:
        app.stop()


def _viser_version() -> str:
    import viser

    return str(viser.__version__)
