"""Off loopback every control and state path needs the token: a real `teleop-app --host
0.0.0.0` (generated token) is tried on each path with no token, a wrong one and the right
one; the token is compared in constant time and never appears in its logs after the
start-up banner (every Python logger at DEBUG)."""

from __future__ import annotations

import re
from pathlib import Path

import aiohttp
import pytest

from teleop_app import security
from teleop_app.security import AccessPolicy
from tests.reliability.apps import BANNER_END, AppProcess, http_status
from tests.teleop_app.conftest import run_async


def _paths(app: AppProcess) -> list[tuple[str, str, bytes | None]]:
    xr, dash = f"http://127.0.0.1:{app.xr_port}", f"http://127.0.0.1:{app.port}"
    return [("GET", f"{xr}/", None), ("GET", f"{xr}/keyboard", None),
            ("GET", f"{xr}/api/status", None), ("GET", f"{xr}/api/jobs", None),
            ("POST", f"{xr}/api/jobs", b'{"command": ["dataset", "info", "x"]}'),
            ("GET", f"{xr}/api/jobs/nope", None), ("DELETE", f"{xr}/api/jobs/nope", None),
            ("GET", f"{dash}/", None)]


async def _ws_status(url: str, headers: dict[str, str] | None = None) -> int:
    async with aiohttp.ClientSession() as session:
        try:
            async with session.ws_connect(url, headers=headers) as ws:
                await ws.close()
                return 101
        except aiohttp.WSServerHandshakeError as exc:
            return exc.status


@pytest.mark.slow
def test_every_path_needs_the_token_and_the_token_stays_out_of_the_logs(
        tmp_path: Path) -> None:
    app = AppProcess(tmp_path, tmp_path / "rec", host="0.0.0.0", debug_logging=True)
    try:
        banner = app.log()
        token = re.search(r"\?token=([A-Za-z0-9_\-]+)", banner).group(1)  # type: ignore[union-attr]
        wrong = [token[:-1] + ("A" if token[-1] != "A" else "B"), token[:8], "x" * len(token)]
        websockets = [f"ws://127.0.0.1:{app.xr_port}/ws", f"ws://127.0.0.1:{app.port}/",
                      f"ws://127.0.0.1:{app.xr_port}/video"]
        for method, url, body in _paths(app):
            assert http_status(url, method=method, body=body) == 401, (method, url)
            for bad in wrong:
                assert http_status(f"{url}?token={bad}", method=method, body=body) == 401
                assert http_status(url, {"Authorization": f"Bearer {bad}"}, method,
                                   body) == 401
            good = http_status(f"{url}?token={token}", method=method, body=body)
            assert good not in (401, 403), (method, url, good)  # 200, 201, 404 (no such job)
            # A Referer carrying the token (a page opened from a ?token= URL) must not
            # reach viser's DEBUG header log either.
            assert http_status(url, {"Authorization": f"Bearer {token}",
                                     "Referer": f"http://127.0.0.1:{app.port}/?token={token}"},
                               method, body) not in (401, 403)
        for url in websockets:
            assert run_async(_ws_status(url)) == 401, url
            for bad in wrong:
                assert run_async(_ws_status(f"{url}?token={bad}")) == 401, url
            assert run_async(_ws_status(f"{url}?token={token}")) == 101, url
        assert run_async(_ws_status(websockets[0], {"Authorization": f"Bearer {token}"})) \
            == 101
        app.token = token  # the helpers below send ?token=
        app.record(frames=2)  # exercise recording and status with the token too
        app.save()
    finally:
        code = app.stop()
    assert code == 0
    log = app.log()
    after_banner = log[log.index(BANNER_END):]
    assert token not in after_banner, "the token was logged after start-up"
    assert log.count(token) <= 3  # the three URLs of the banner, nothing else


def test_the_token_is_compared_in_constant_time(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every check goes through hmac.compare_digest (no `==` short-circuit on the token)."""
    calls: list[tuple[bytes, bytes]] = []
    real = security.hmac.compare_digest

    def spy(a: bytes, b: bytes) -> bool:
        calls.append((a, b))
        return real(a, b)
    monkeypatch.setattr(security.hmac, "compare_digest", spy)
    policy = AccessPolicy("0.0.0.0", None)
    token = policy.token
    assert token is not None
    cases = [({"token": token}, {}, None, True), ({"token": token[:-1]}, {}, None, False),
             ({}, {"Authorization": f"Bearer {token}x"}, None, False),
             ({}, {}, {security.COOKIE: token}, True)]
    for query, headers, cookies, expected in cases:
        assert policy.allows(query, headers, cookies) is expected
    assert len(calls) == len(cases)
