"""The grasp-box labelling page in Chromium: drag a box, save with Enter, skip, go back."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from robograsp.collect import CollectConfig, collect

pytestmark = pytest.mark.slow


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_drag_save_skip_and_back(browser: Any, tmp_path: Path) -> None:
    collect(CollectConfig(task="pick_big", episodes=2, out=tmp_path / "eps", seed=5),
            progress=False)
    port = _port()
    out = tmp_path / "yolo"
    proc = subprocess.Popen([str(Path(sys.executable).with_name("robograsp")), "detector",
                             "label-ui", str(tmp_path / "eps"), "--out", str(out),
                             "--frames", "4", "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    context = browser.new_context(viewport={"width": 900, "height": 900})
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=1)
                break
            except OSError:
                time.sleep(0.2)
        page = context.new_page()
        page.goto(f"http://127.0.0.1:{port}/")
        page.get_by_text("frame 1/").wait_for(timeout=10_000)
        canvas = page.locator("#canvas")
        page.wait_for_function("document.getElementById('canvas').width === 640")
        box = canvas.bounding_box()
        assert box is not None and abs(box["width"] - 642) < 1  # 320x240 at 2x + 1 px border
        x0, y0 = box["x"] + 1, box["y"] + 1  # the content box starts inside the border
        # Drag from image pixel (100, 60) to (140, 110) (canvas pixels are 2x).
        page.mouse.move(x0 + 200, y0 + 120)
        page.mouse.down()
        page.mouse.move(x0 + 250, y0 + 170, steps=4)
        page.mouse.move(x0 + 280, y0 + 220, steps=4)
        page.mouse.up()
        page.keyboard.press("Enter")
        page.get_by_text("frame 2/").wait_for(timeout=5_000)
        labels = list((out / "labels").rglob("*.txt"))
        assert len(labels) == 1
        cls, cx, cy, w, h = (float(v) for v in labels[0].read_text().split())
        assert cls == 0
        # Back to pixels of the 320x240 frame: (100, 60)-(140, 110), within 2 px.
        assert abs((cx - w / 2) * 320 - 100) <= 2 and abs((cx + w / 2) * 320 - 140) <= 2
        assert abs((cy - h / 2) * 240 - 60) <= 2 and abs((cy + h / 2) * 240 - 110) <= 2
        assert (out / "images" / labels[0].parent.name / (labels[0].stem + ".jpg")).is_file()
        # Skip frame 2, then come back to frame 1 and find the saved box.
        page.keyboard.press("s")
        page.get_by_text("frame 3/").wait_for(timeout=5_000)
        assert '"' in (out / "skipped.json").read_text()
        page.keyboard.press("p")
        page.keyboard.press("p")
        page.get_by_text("frame 1/").wait_for(timeout=5_000)
        page.get_by_text("saved").wait_for(timeout=5_000)
        assert (out / "data.yaml").is_file()
    finally:
        context.close()
        proc.terminate()
        proc.wait(timeout=10)
