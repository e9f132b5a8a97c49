"""Off loopback (or with --token) the dashboard is behind a token-checking proxy."""

from __future__ import annotations

import socket
from pathlib import Path

import aiohttp
import pytest

from teleop_app.app import TeleopApp
from teleop_app.config import AppConfig
from tests.teleop_app.conftest import run_async


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_proxy_refuses_requests_and_websockets_without_the_token(tmp_path: Path) -> None:
    token = "proxy-token-0123456789"
    port = _port()
    app = TeleopApp(AppConfig(task="pick_big", xr_http=True, port=port, xr_port=_port(),
                              out=tmp_path / "rec", cert_dir=tmp_path / "c", token=token))
    app.start()
    base = f"http://127.0.0.1:{port}"

    async def scenario() -> None:
        # unsafe=True: keep cookies for an IP-address host, as a browser does.
        async with aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True)) as session:
            for url in (f"{base}/", f"{base}/?token=wrong", f"{base}/assets/x.js"):
                async with session.get(url) as r:
                    assert r.status == 401, url
            with pytest.raises(aiohttp.WSServerHandshakeError) as err:
                await session.ws_connect(f"ws://127.0.0.1:{port}/")
            assert err.value.status == 401
            async with session.get(f"{base}/?token={token}&x=1",
                                   allow_redirects=False) as r:
                # The token is traded for the cookie and dropped from the URL.
                assert r.status == 303 and "robograsp_token" in r.cookies
                assert r.headers["Location"] == "/?x=1"
                cookie = r.cookies["robograsp_token"]
                assert cookie["httponly"] and cookie["samesite"] == "Strict"
            async with session.get(f"{base}/") as r:
                assert r.status == 200
            # The cookie now authorises the same client's WebSocket (what the page does).
            async with session.ws_connect(f"ws://127.0.0.1:{port}/") as ws:
                assert not ws.closed
    try:
        run_async(scenario())
    finally:
        app.stop()
