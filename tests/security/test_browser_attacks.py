"""Attacks from a real page in a real browser: a foreign site open in the operator's
Chromium tries to take the seat and jog the arm over /ws, press dashboard buttons over
viser's WebSocket, start a job with a no-CORS text/plain POST and read the status; a
DNS-rebinding page reaches the app under its own name. All of it must fail, and the arm,
the seat and the jobs folder must be as they were. The app runs with no token on loopback
(`--no-token`, its most open mode): the browser rules alone must stop the page.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.teleop_app.conftest import free_port, start_app

pytestmark = pytest.mark.slow

ATTACK_JS = """
async ({xr, dash, viser, recordings}) => {
  const out = {};
  const ws = (url, protocols, messages) => new Promise((resolve) => {
    let s;
    try { s = new WebSocket(url, protocols); } catch (e) { resolve("throw"); return; }
    s.onopen = () => {
      for (const m of messages) s.send(m);
      setTimeout(() => resolve("open"), 300);
    };
    s.onerror = () => resolve("error");
  });
  const jog = [JSON.stringify({v: 1, type: "take_control"})];
  for (let i = 0; i < 20; i++) jog.push(JSON.stringify({v: 1, type: "key", key: "r"}));
  out.ws = await ws(`ws://127.0.0.1:${xr}/ws?client=keyboard`, [], jog);
  out.viser = await ws(`ws://127.0.0.1:${dash}/`, ["viser-v" + viser], []);
  try {
    await fetch(`http://127.0.0.1:${xr}/api/jobs`, {method: "POST", mode: "no-cors",
      headers: {"Content-Type": "text/plain"},
      body: JSON.stringify({command: ["detector", "label", recordings, "--weights", "x.pt"]})});
    out.post = "sent";
  } catch (e) { out.post = "error"; }
  try {
    const r = await fetch(`http://127.0.0.1:${xr}/api/status`);
    out.read = await r.text();
  } catch (e) { out.read = "blocked"; }
  return out;
}
"""


class _EvilSite:
    """A page on another origin of this machine (a local dev server, a downloaded page)."""

    def __init__(self) -> None:
        from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

        class Page(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802
                body = b"<html><body>cat pictures</body></html>"
                self.send_response(200)
                self.send_header("Content-Type", "text/html")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", free_port()), Page)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def evil() -> Iterator[_EvilSite]:
    site = _EvilSite()
    yield site
    site.close()


def test_a_foreign_page_in_the_operators_browser_cannot_move_or_run_anything(
        browser: Any, evil: _EvilSite, tmp_path: Path) -> None:
    import viser

    app = start_app(tmp_path, dashboard=True)
    context = browser.new_context()
    try:
        before = np.array(app.status()["ee_pos"])
        page = context.new_page()
        page.goto(evil.url)
        out = page.evaluate(ATTACK_JS, {"xr": app.cfg.xr_port, "dash": app.cfg.port,
                                        "viser": viser.__version__,
                                        "recordings": str(app.cfg.out)})
        time.sleep(0.5)
        assert out["ws"] == "error" and out["viser"] == "error", out
        assert out["read"] == "blocked", out  # and the server refused it before CORS did
        s = app.status()
        np.testing.assert_allclose(s["ee_pos"], before, atol=1e-3)
        assert s["control"]["operator"] is None
        assert app.jobs.list() == []
        assert not app.cfg.jobs_folder.exists() or not any(app.cfg.jobs_folder.iterdir())
        assert app.xr_server.refused >= 3  # ws, POST, GET: each seen and turned away
        assert app.proxy is not None and app.proxy.refused >= 1  # viser's WebSocket
    finally:
        context.close()
        app.stop()


def test_a_dns_rebinding_page_reads_nothing(browser: Any, tmp_path: Path) -> None:
    """The browser resolves attacker.example to 127.0.0.1, as after a rebinding; the page
    is then same-origin with itself only, and every request carries its Host."""
    from tests.chromium import CHROMIUM, CHROMIUM_ARGS

    app = start_app(tmp_path, dashboard=True)
    try:
        # A second Chromium, whose resolver the "attacker" controls.
        b = browser.browser_type.launch(executable_path=str(CHROMIUM), headless=True, args=[
            *CHROMIUM_ARGS, "--host-resolver-rules=MAP attacker.example 127.0.0.1"])
        try:
            page = b.new_page()
            for port, path in ((app.cfg.xr_port, "/api/status"),
                               (app.cfg.xr_port, "/api/jobs"),
                               (app.cfg.xr_port, "/keyboard"), (app.cfg.port, "/")):
                response = page.goto(f"http://attacker.example:{port}{path}")
                assert response is not None and response.status == 403, (port, path)
                assert "ee_pos" not in page.content()
            # The page's own script, now "same-origin" with the app's port, is refused.
            page.goto(f"http://attacker.example:{app.cfg.xr_port}/static/none")
            got = page.evaluate("""async (xr) => {
                const r = await fetch(`http://attacker.example:${xr}/api/jobs`, {
                  method: "POST", headers: {"Content-Type": "application/json"},
                  body: JSON.stringify({command: ["train", "--help"]})});
                return r.status; }""", app.cfg.xr_port)
            assert got == 403
        finally:
            b.close()
        assert app.jobs.list() == []
    finally:
        app.stop()


def test_the_keyboard_page_still_jogs_with_the_app_s_own_origin(browser: Any,
                                                               tmp_path: Path) -> None:
    app = start_app(tmp_path, dashboard=True)
    context = browser.new_context()
    try:
        page = context.new_page()
        page.goto(f"http://127.0.0.1:{app.cfg.xr_port}/keyboard")
        page.get_by_text("ee=").wait_for(timeout=10_000)
        before = np.array(app.status()["ee_pos"])
        for _ in range(3):
            page.keyboard.press("r")
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            if app.status()["ee_pos"][2] - before[2] > 0.025:
                break
            time.sleep(0.05)
        assert app.status()["ee_pos"][2] - before[2] > 0.025, json.dumps(app.status())
    finally:
        context.close()
        app.stop()
