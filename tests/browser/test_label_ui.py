"""The grasp-box labelling page in Chromium: drag a box, save with Enter, skip, go back;
with --obb, turn the box and save its corners."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from robograsp.collect import CollectConfig, collect

pytestmark = pytest.mark.slow


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start(eps: Path, out: Path, *extra: str) -> tuple[subprocess.Popen, int]:
    port = _port()
    proc = subprocess.Popen([str(Path(sys.executable).with_name("robograsp")), "detector",
                             "label-ui", str(eps), "--out", str(out),
                             "--frames", "4", "--port", str(port), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=1)
            return proc, port
        except OSError:
            assert proc.poll() is None, proc.communicate()[0]
            time.sleep(0.2)
    proc.terminate()
    raise AssertionError(f"label-ui did not answer on port {port} in 30 s")


def _drag_first_frame(page: Any, port: int) -> None:
    """Open the page and drag from image pixel (100, 60) to (140, 110) of the 320x240 frame
    (canvas pixels are 2x)."""
    page.goto(f"http://127.0.0.1:{port}/")
    page.get_by_text("frame 1/").wait_for(timeout=10_000)
    page.wait_for_function("document.getElementById('canvas').width === 640")
    box = page.locator("#canvas").bounding_box()
    assert box is not None and abs(box["width"] - 642) < 1  # 320x240 at 2x + 1 px border
    x0, y0 = box["x"] + 1, box["y"] + 1  # the content box starts inside the border
    page.mouse.move(x0 + 200, y0 + 120)
    page.mouse.down()
    page.mouse.move(x0 + 250, y0 + 170, steps=4)
    page.mouse.move(x0 + 280, y0 + 220, steps=4)
    page.mouse.up()


def test_drag_save_skip_and_back(browser: Any, tmp_path: Path) -> None:
    collect(CollectConfig(task="pick_big", episodes=2, out=tmp_path / "eps", seed=5),
            progress=False)
    out = tmp_path / "yolo"
    proc, port = _start(tmp_path / "eps", out)
    context = browser.new_context(viewport={"width": 900, "height": 900})
    try:
        page = context.new_page()
        _drag_first_frame(page, port)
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


def test_an_oriented_box_is_turned_and_saved_as_its_four_corners(
        browser: Any, tmp_path: Path) -> None:
    """label-ui --obb: a dragged 40x50 px box turned 6 x 5 deg one way and 1 deg back is
    saved as the four corners of a 40x50 px box at 29 deg about the same centre, in a
    dataset marked oriented for `detector train`; the same folder reopened without --obb is
    refused (its label files would be read as the wrong kind)."""
    collect(CollectConfig(task="pick_big", episodes=2, out=tmp_path / "eps", seed=5),
            progress=False)
    out = tmp_path / "yolo"
    proc, port = _start(tmp_path / "eps", out, "--obb")
    context = browser.new_context(viewport={"width": 900, "height": 900})
    try:
        page = context.new_page()
        _drag_first_frame(page, port)
        for key in ["]"] * 6 + ["{"]:
            page.keyboard.press(key)
        page.get_by_text("last box at 29°").wait_for(timeout=5_000)
        page.keyboard.press("Enter")
        page.get_by_text("frame 2/").wait_for(timeout=5_000)
    finally:
        context.close()
        proc.terminate()
        proc.wait(timeout=10)
    labels = list((out / "labels").rglob("*.txt"))
    assert len(labels) == 1
    cls, *rest = (float(v) for v in labels[0].read_text().split())
    assert cls == 0 and len(rest) == 8
    c = np.array(rest).reshape(4, 2) * [320, 240]
    assert np.allclose(c.mean(axis=0), [120, 85], atol=2), c
    assert abs(np.linalg.norm(c[1] - c[0]) - 40) <= 2 and abs(np.linalg.norm(c[3] - c[0]) - 50) <= 2
    side = c[1] - c[0]
    assert abs(math.degrees(math.atan2(side[1], side[0])) - 29) <= 1, c
    assert abs(float(np.dot(c[1] - c[0], c[3] - c[0]))) < 0.05 * 40 * 50  # still a rectangle
    # What `detector train` reads to build the OBB model (robograsp/detection/train.py).
    assert yaml.safe_load((out / "data.yaml").read_text())["boxes"] == "obb"
    again = subprocess.run([str(Path(sys.executable).with_name("robograsp")), "detector",
                            "label-ui", str(tmp_path / "eps"), "--out", str(out),
                            "--frames", "4", "--port", str(_port())],
                           capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "oriented (--obb) labels" in again.stderr, again.stderr
