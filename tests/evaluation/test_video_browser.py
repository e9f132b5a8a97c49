"""Rollout videos play in a browser: a `write_video` MP4 loaded in a `<video>` element of
headless Chromium decodes (readyState >= 2), knows its duration, and plays (currentTime
advances). OpenCV's mp4v (MPEG-4 Part 2) fails here: Chromium has no decoder for it."""

from __future__ import annotations

import functools
import http.server
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robograsp.evaluation.video import annotate, write_video

FPS = 10.0
N_FRAMES = 30  # 3 s
W, H = 160, 120

PAGE = """<!doctype html><html><body>
<video id="v" src="rollout.mp4" muted playsinline preload="auto"></video>
</body></html>"""


def _frames() -> list[np.ndarray]:
    """A moving gradient with a grasp box drawn on it, as `evaluate` annotates frames."""
    y, x = np.mgrid[0:H, 0:W]
    box = np.array([0.0, 0.5, 0.5, 0.3, 0.4, 0.9])
    out = []
    for i in range(N_FRAMES):
        rgb = np.stack([(x * 255 // W + 8 * i) % 256, y * 255 // H,
                        np.full_like(x, 40 + 5 * i)], axis=-1).astype(np.uint8)
        out.append(annotate(rgb, box))
    return out


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: Any) -> None:
        pass


@pytest.fixture
def served(tmp_path: Path) -> Iterator[str]:
    """tmp_path over HTTP on 127.0.0.1 (loopback only, as every test here)."""
    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(_Quiet, directory=str(tmp_path)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)


def test_a_rollout_video_plays_in_chromium(browser: Any, served: str, tmp_path: Path) -> None:
    write_video(tmp_path / "rollout.mp4", _frames(), FPS)
    (tmp_path / "index.html").write_text(PAGE, encoding="utf-8")
    context = browser.new_context()
    page = context.new_page()
    try:
        page.goto(f"{served}/index.html")
        state = page.evaluate("""() => new Promise(resolve => {
            const v = document.getElementById('v');
            const done = () => resolve({ready: v.readyState, duration: v.duration,
                                        error: v.error && v.error.code,
                                        message: v.error && v.error.message});
            if (v.readyState >= 2 || v.error) return done();
            v.addEventListener('loadeddata', done);
            v.addEventListener('error', done);
            setTimeout(done, 10000);
        })""")
        assert state["error"] is None, f"Chromium cannot decode the rollout video: {state}"
        assert state["ready"] >= 2, state
        assert state["duration"] == pytest.approx(N_FRAMES / FPS, abs=0.15), state
        played = page.evaluate("""async () => {
            const v = document.getElementById('v');
            const start = v.currentTime;
            await v.play();
            await new Promise(r => setTimeout(r, 1200));
            return {start, now: v.currentTime, paused: v.paused, error: v.error && v.error.code};
        }""")
        assert played["error"] is None and played["now"] > played["start"] + 0.3, played
    finally:
        context.close()


def test_odd_sizes_and_fractional_rates_are_h264_yuv420p(tmp_path: Path) -> None:
    import av

    frames = [np.full((121, 161, 3), 10 * i, np.uint8) for i in range(9)]
    path = write_video(tmp_path / "odd.mp4", frames, 7.5)
    with av.open(str(path)) as c:
        stream = c.streams.video[0]
        assert stream.codec_context.name == "h264" and stream.pix_fmt == "yuv420p"
        assert (stream.width, stream.height) == (162, 122)  # padded to even
        times = [float(f.time) for f in c.decode(stream)]
    np.testing.assert_allclose(times, np.arange(9) / 7.5, atol=1e-3)
