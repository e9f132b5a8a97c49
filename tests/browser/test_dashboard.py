"""The Viser dashboard in headless Chromium: record one episode with its buttons, then
check the saved file with `robograsp dataset check`.

Set ROBOGRASP_DOCS_SCREENSHOTS=1 to also refresh docs/images/dashboard.png with the
screenshot taken mid-episode (otherwise it only goes to the test's tmp_path).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
DOCS_SCREENSHOT = REPO / "docs" / "images" / "dashboard.png"

# Mean brightness of each GUI camera image whose pixels have arrived (blob: JPEGs sent by
# the server); the initial placeholder is black, so > 10 means a real camera frame.
IMAGE_BRIGHTNESS = """
() => Array.from(document.querySelectorAll('img'))
  .filter((img) => img.src.startsWith('blob:') && img.complete && img.naturalWidth > 0)
  .map((img) => {
    const c = document.createElement('canvas');
    c.width = img.naturalWidth; c.height = img.naturalHeight;
    const ctx = c.getContext('2d');
    ctx.drawImage(img, 0, 0);
    const d = ctx.getImageData(0, 0, c.width, c.height).data;
    let sum = 0;
    for (let i = 0; i < d.length; i += 4) sum += d[i] + d[i + 1] + d[i + 2];
    return sum / (3 * d.length / 4);
  })
"""


def _robograsp_cli() -> str:
    exe = Path(sys.executable).with_name("robograsp")
    if exe.exists():
        return str(exe)
    found = shutil.which("robograsp")
    assert found, "the `robograsp` console script is not installed (pip install -e .)"
    return found


@pytest.mark.parametrize("teleop_app", ["loopback", "lan-token"], indirect=True)
def test_record_episode_from_dashboard(teleop_app: Any, browser: Any, tmp_path: Path) -> None:
    app = teleop_app
    context = browser.new_context(viewport={"width": 1280, "height": 1150})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    try:
        page.goto(app.dashboard_url)
        start = page.get_by_role("button", name="Start recording")
        start.wait_for(state="visible", timeout=30_000)
        # Both camera feeds (front, wrist) show real frames, not the black placeholder.
        # 30 s, as for the page itself: 15 s ran out once on a fresh clone's loaded run.
        page.wait_for_function(
            f"(() => {{ const b = ({IMAGE_BRIGHTNESS})(); "
            "return b.length >= 2 && b.every((v) => v > 10); })()", timeout=30_000)

        start.click()
        app.wait_for(lambda s: s["recording"] and s["frames"] > 5, timeout=10.0,
                      what="the recorder to run (frames > 5)")
        page.get_by_text("● REC").wait_for(state="visible", timeout=5_000)

        # Mid-episode screenshot: without the software-WebGL notice, zoomed on the twin.
        close = page.locator(".mantine-Notification-closeButton")
        if close.count():
            close.first.click()
        canvas = page.locator("canvas").first
        box = canvas.bounding_box()
        if box is not None:
            page.mouse.move(box["x"] + box["width"] * 0.4, box["y"] + box["height"] * 0.5)
            page.mouse.wheel(0, -1200)
            page.wait_for_timeout(500)
        shot = tmp_path / "dashboard.png"
        page.screenshot(path=str(shot))
        if os.environ.get("ROBOGRASP_DOCS_SCREENSHOTS") == "1":
            DOCS_SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(shot, DOCS_SCREENSHOT)

        page.get_by_role("button", name="Stop + Save").click()
        s = app.wait_for(lambda s: s["episodes_saved"] == 1, timeout=15.0,
                         what="the episode to be saved")
        assert not s["recording"] and s["error"] is None, s
        saved = Path(s["last_saved"])
        assert saved.is_file() and saved.parent == app.out, s
        page.get_by_text(saved.name, exact=True).first.wait_for(state="visible", timeout=5_000)
        # Every frame the real page sent passed the proxy's input check (dashboard/inputs.py).
        assert s["rejected_messages"] == 0, app.app.proxy.last_rejected
    finally:
        context.close()
    assert not errors, f"errors on the dashboard page: {errors}"

    result = subprocess.run([_robograsp_cli(), "dataset", "check", str(app.out)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr


def test_dashboard_behind_the_token_proxy(browser: Any, tmp_path: Path) -> None:
    """With a token, the dashboard is only reachable through the proxy: a browser without
    the token gets 401; with ?token= the page and its WebSocket (cookie) both work."""
    from teleop_app.app import TeleopApp
    from teleop_app.config import AppConfig
    from tests.browser.conftest import _two_free_ports

    port, xr_port = _two_free_ports()
    token = "lab-token-0123456789"
    app = TeleopApp(AppConfig(task="pick_cup", xr_http=True, port=port, xr_port=xr_port,
                              out=tmp_path / "rec", cert_dir=tmp_path / "certs", token=token))
    app.start()
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    try:
        page = context.new_page()
        response = page.goto(f"http://127.0.0.1:{port}/")
        assert response is not None and response.status == 401
        assert app.urls()["dashboard"].endswith(f"?token={token}")
        page.goto(f"http://127.0.0.1:{port}/?token={token}")
        # The GUI only renders once the page's WebSocket got through the proxy.
        page.get_by_role("button", name="Start recording").wait_for(state="visible",
                                                                    timeout=30_000)
        assert app.proxy is not None and app.proxy.refused >= 1
    finally:
        context.close()
        app.stop()


@pytest.mark.parametrize("teleop_app", ["loopback", "lan-token"], indirect=True)
def test_keyboard_page_jogs_the_target_and_records(teleop_app: Any, browser: Any) -> None:
    app = teleop_app
    context = browser.new_context()
    page = context.new_page()
    try:
        page.goto(app.keyboard_url)
        page.get_by_text("ee=").wait_for(timeout=10_000)  # status arrived: socket is open
        start = app.status()["ee_pos"]
        for key in ["w"] * 5 + ["d"] * 3 + ["r"] * 2:
            page.keyboard.press(key)
        s = app.wait_for(lambda s: abs(s["ee_pos"][0] - start[0] - 0.05) < 0.004
                         and abs(s["ee_pos"][1] - start[1] + 0.03) < 0.004
                         and abs(s["ee_pos"][2] - start[2] - 0.02) < 0.004,
                         timeout=10.0, what="the arm to follow 5 x W, 3 x D, 2 x R")
        page.keyboard.press("e")
        page.keyboard.press("e")
        app.wait_for(lambda s: abs(s["gripper_command"] - 0.5) < 1e-6, timeout=5.0,
                     what="two E presses to close the gripper halfway")
        page.keyboard.press(" ")
        app.wait_for(lambda s: s["recording"] and s["frames"] > 3, timeout=10.0,
                     what="Space to start recording")
        page.keyboard.press("Backspace")
        s = app.wait_for(lambda s: not s["recording"], timeout=10.0,
                         what="Backspace to discard")
        assert s["episodes_saved"] == 0
    finally:
        context.close()
