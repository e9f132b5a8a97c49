"""Prompt boxes in headless Chromium on the dashboard's front feed: a mouse drag sets the
box in image pixels (±2 px), a click inside a detected item adopts its box, and the next
PickGoods episode stores the prompt."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from robograsp.data.reader import EpisodeReader
from teleop_app.perception.prompt import PromptBox, ViewCamera
from tests.browser.conftest import _two_free_ports

pytestmark = pytest.mark.slow


def _poll(predicate: Any, timeout: float) -> Any:
    """predicate()'s first truthy value within `timeout` seconds, else None."""
    deadline = time.monotonic() + timeout
    while not (value := predicate()):
        if time.monotonic() > deadline:
            return None
        time.sleep(0.05)
    return value


def _wait(predicate: Any, timeout: float, what: str) -> Any:
    if (value := _poll(predicate, timeout)) is None:
        pytest.fail(f"timed out after {timeout} s waiting for {what}")
    return value


@pytest.fixture
def goods_app(tmp_path: Path) -> Any:
    from teleop_app.app import TeleopApp
    from teleop_app.config import AppConfig

    port, xr_port = _two_free_ports()
    app = TeleopApp(AppConfig(task="pick_goods", xr_http=True, port=port, xr_port=xr_port,
                              out=tmp_path / "rec", cert_dir=tmp_path / "certs"))
    try:
        app.start()
        yield app
    finally:
        app.stop()


def test_drag_and_click_set_the_prompt(goods_app: Any, browser: Any, tmp_path: Path) -> None:
    app = goods_app
    view = app.dashboard.prompt_view
    plane = view.plane
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    page = context.new_page()
    try:
        page.goto(app.urls()["dashboard"])
        button = page.get_by_role("button", name="Draw prompt")
        button.wait_for(state="visible", timeout=30_000)
        close = page.locator(".mantine-Notification-closeButton")
        if close.count():
            close.first.click()
        button.click()
        client = _wait(lambda: next(iter(app.dashboard.server.get_clients().values()), None),
                       5, "the page's viser client")
        canvas = page.locator("canvas").first.bounding_box()

        def on_screen(u: float, v: float) -> tuple[float, float]:
            sx, sy = cam.project(plane.world(u, v))
            return canvas["x"] + sx * canvas["width"], canvas["y"] + sy * canvas["height"]

        # Drag a box from pixel (40, 30) to (170, 150). On a loaded machine the page can
        # take the first drag before it has switched the canvas from orbiting to
        # rect-select (the drag then turns the view instead): aim again and drag again,
        # at most three times, as an operator would.
        prompt: PromptBox | None = None
        for _ in range(3):
            view.aim(client)
            _wait(lambda: view.active and abs(np.dot(client.camera.look_at - plane.center,
                                                     plane.normal)) < 1e-3
                  and np.dot(client.camera.position - plane.center, plane.normal) < -0.1, 10,
                  "the camera to face the feed")
            page.wait_for_timeout(800)  # the feed image arrives and the camera settles
            cam = ViewCamera(np.asarray(client.camera.position),
                             np.asarray(client.camera.wxyz), float(client.camera.fov),
                             float(client.camera.aspect))
            page.mouse.move(*on_screen(40, 30))
            page.mouse.down()
            for f in np.linspace(0, 1, 8):
                page.mouse.move(*on_screen(40 + 130 * f, 30 + 120 * f))
            page.mouse.up()
            if (prompt := _poll(lambda: app.prompt, 5)) is not None:
                break
        assert prompt is not None, "three drags on the feed set no prompt"
        assert prompt.source == "drawn"
        assert np.allclose((prompt.x0, prompt.y0, prompt.x1, prompt.y1), (40, 30, 170, 150),
                           atol=2.0), prompt
        s = _wait(lambda: (st := _status(app))["prompt"] and st, 2, "the prompt in status")
        assert s["prompt"]["box_px"] == [round(v, 2) for v in
                                         (prompt.x0, prompt.y0, prompt.x1, prompt.y1)]
        # The box is drawn on the feed where it was dragged (magenta at its top edge).
        page.wait_for_timeout(600)
        shot = cv2.imdecode(np.frombuffer(page.screenshot(), np.uint8), cv2.IMREAD_COLOR)
        cv2.imwrite(str(tmp_path / "prompt.png"), shot)
        x, y = on_screen(105, prompt.y0 + 0.5)
        b, g, r = shot[round(y), round(x)].astype(int)
        assert r > 150 and b > 150 and g < 110, (r, g, b)

        # Click inside a detected item (the twin's boxes: no --detector): its box wins.
        snapshot = app.rig.latest()
        boxes = snapshot.object_boxes
        k = max(range(len(boxes)), key=lambda i: boxes[i][3] * boxes[i][4])
        item = boxes[k]
        want = PromptBox.from_grasp_box(item, plane.width, plane.height)
        page.mouse.click(*on_screen((want.x0 + want.x1) / 2, (want.y0 + want.y1) / 2))
        clicked = _wait(lambda: app.prompt if app.prompt and app.prompt.source == "detection"
                        else None, 5, "the clicked detection to become the prompt")
        assert clicked.cls == int(item[0])
        assert np.allclose(clicked.grasp_box()[:5], item[:5], atol=1e-6)
        # The page's camera poses, drags and clicks all passed the proxy's input check.
        assert _status(app)["rejected_messages"] == 0, app.proxy.last_rejected
    finally:
        context.close()

    # The next PickGoods episode stores the operator's prompt.
    app.start_recording()
    _wait(lambda: app.recorder.status().frames > 3, 10, "frames")
    path = app.stop_and_save("failure")
    with EpisodeReader(path) as r:
        assert np.allclose(r.meta.prompt_box, clicked.grasp_box())


def _status(app: Any) -> dict[str, Any]:
    return app.status()
