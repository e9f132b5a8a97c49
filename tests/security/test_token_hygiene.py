"""The token stays where it belongs: out of the process list, out of child processes'
environments, out of URLs once a page has its cookie, and never sent in clear over HTTPS.
A real `teleop-app` process for the first two; an in-process app with TLS for the cookie."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import aiohttp
import pytest

from tests.reliability.apps import ROOT, AppProcess
from tests.teleop_app.conftest import run_async, start_app

TOKEN = "hygiene-token-0123456789abcdef"


def _environ(pid: int) -> bytes:
    return Path(f"/proc/{pid}/environ").read_bytes()


@pytest.mark.parametrize("via", ["file", "env"])
def test_a_token_from_a_file_or_the_environment_is_in_no_command_line_or_child(
        tmp_path: Path, via: str) -> None:
    app = AppProcess(tmp_path, tmp_path / "rec", token=TOKEN, token_via=via)
    try:
        status = app.status()  # with ?token=: the token given is the one required
        assert Path(f"/proc/{app.pid}/cmdline").read_bytes().find(TOKEN.encode()) < 0
        children = [status["loop_pid"], status["writer_pid"]]
        assert all(isinstance(pid, int) for pid in children), status
        for pid in children:  # the control loop and the episode writer
            assert TOKEN.encode() not in _environ(pid), f"pid {pid} inherited the token"
            assert b"ROBOGRASP_TOKEN" not in _environ(pid)
        app.token = None
        with pytest.raises(Exception, match="401"):
            app.status()
    finally:
        assert app.stop() == 0
    banner = app.log()
    assert f"?token={TOKEN}" in banner  # the operator still gets working URLs


def test_bad_token_options_are_refused_with_the_reason(tmp_path: Path) -> None:
    def run(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "teleop_app.cli", "--sim", *args],
                              capture_output=True, text=True, timeout=120, cwd=ROOT,
                              env=env)
    lan = run("--host", "0.0.0.0", "--no-token")
    assert lan.returncode == 2 and "--no-token" in lan.stderr and "loopback" in lan.stderr
    short = tmp_path / "short"
    short.write_text("abc\n")
    bad = run("--token-file", str(short))
    assert bad.returncode == 2 and str(short) in bad.stderr and "16" in bad.stderr
    missing = run("--token-file", str(tmp_path / "nope"))
    assert missing.returncode == 2 and "nope" in missing.stderr
    for proc in (lan, bad, missing):
        assert "Traceback" not in proc.stderr


def test_over_https_the_cookie_is_secure_and_the_url_loses_its_token(tmp_path: Path) -> None:
    app = start_app(tmp_path, dashboard=True, xr_http=False, token=TOKEN)
    try:
        url = f"https://127.0.0.1:{app.cfg.xr_port}/?token={TOKEN}&client=headset"

        async def first_load() -> tuple[int, str, str]:
            async with aiohttp.ClientSession() as s:
                async with s.get(url, ssl=False, allow_redirects=False) as r:
                    return r.status, r.headers["Location"], r.headers["Set-Cookie"]
        status, location, cookie = run_async(first_load())
        assert status == 303 and location == "/?client=headset"
        assert TOKEN not in location
        flags = {f.strip().lower() for f in cookie.split(";")[1:]}
        assert {"httponly", "secure", "samesite=strict", "path=/"} <= flags, cookie
        assert re.match(rf"robograsp_token={TOKEN};", cookie)
    finally:
        app.stop()
