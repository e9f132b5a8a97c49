"""The headset's camera panels, and what they cost the pose stream
(`python -m benchmarks.xr_video [--seconds 20]`).

`teleop-app --sim` (in this process, cameras at 30 fps) and the headset page in headless
Chromium with an emulated Quest 3 (IWER), in VR, clutch held and the right controller
moving on a circle, so every pose becomes a joint command. Sampled from /api/status once a
second for `--seconds`: the panels' drawn rate (`xr_video_fps`) and frame age
(`xr_video_age_ms_p50`), the pose rate, and the loop's pose -> command latency; first with
the panels on, then the same page with `?video=0`. Prints a markdown table and one JSON
line; writes benchmarks/results_xr_video.json.
"""

from __future__ import annotations

import argparse
import json
import socket
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import machine_info

HERE = Path(__file__).resolve().parent
IWER_JS = HERE.parent / "tests" / "browser" / "node_modules" / "iwer" / "build" / "iwer.min.js"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking"]
INSTALL = """
(() => {
  const device = new IWER.XRDevice(IWER.metaQuest3);
  device.installRuntime({ forceInstall: true });
  window.__xrDevice = device;
  const c = device.controllers.right, t0 = performance.now();
  const p0 = [c.position.x, c.position.y, c.position.z];
  setInterval(() => {  // a hand moving on a 5 cm circle, 0.5 Hz
    const a = (performance.now() - t0) / 1000 * Math.PI;
    c.position.set(p0[0] + 0.05 * Math.cos(a), p0[1] + 0.05 * Math.sin(a), p0[2]);
  }, 8);
})();
"""
FIELDS = ("xr_video_fps", "xr_video_age_ms_p50", "pose_hz", "latency_ms_p50",
          "latency_ms_p99", "loop_hz")


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _measure(browser: Any, app: Any, url: str, seconds: float) -> dict[str, Any]:
    context = browser.new_context()
    page = context.new_page()
    page.add_init_script(script=IWER_JS.read_text() + "\n;" + INSTALL)
    page.goto(url)
    page.wait_for_function("!document.getElementById('enter-vr').disabled", timeout=20_000)
    page.locator("#enter-vr").click()
    page.wait_for_function("document.getElementById('enter-vr').textContent === 'In VR'",
                           timeout=20_000)
    page.evaluate("() => window.__xrDevice.controllers.right.updateButtonValue('squeeze', 1)")
    deadline = time.monotonic() + 20.0
    while not app.status()["engaged"]:
        if time.monotonic() > deadline:
            raise SystemExit("the clutch never engaged")
        time.sleep(0.1)
    time.sleep(3.0)  # warm-up: textures made, rates settled
    samples: list[dict[str, Any]] = []
    for _ in range(int(seconds)):
        time.sleep(1.0)
        s = app.status()
        samples.append({k: s[k] for k in FIELDS})
    context.close()

    def median(key: str) -> float | None:
        values = [v[key] for v in samples if v[key] is not None]
        return round(float(np.median(values)), 2) if values else None
    return {k: median(k) for k in FIELDS} | {
        "xr_video_fps_lowest": min((v["xr_video_fps"] for v in samples
                                    if v["xr_video_fps"] is not None), default=None)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--out", type=Path, default=HERE / "results_xr_video.json")
    args = parser.parse_args(argv)
    if not IWER_JS.exists():
        print(f"skipped: IWER is not installed ({IWER_JS}); run `npm ci --prefix tests/browser`")
        return 0
    from playwright.sync_api import sync_playwright

    from teleop_app.app import TeleopApp
    from teleop_app.config import AppConfig

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        port, xr_port = _port(), _port()
        app = TeleopApp(AppConfig(sim=True, task="pick_big", xr_http=True, port=port,
                                  xr_port=xr_port, fps=30.0, out=root / "rec",
                                  cert_dir=root / "certs"))
        app.start(dashboard=False)
        try:
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True,
                                             args=CHROMIUM_ARGS)
                base = f"http://127.0.0.1:{xr_port}/"
                on = _measure(browser, app, base, args.seconds)
                off = _measure(browser, app, base + "?video=0", args.seconds)
                browser.close()
        finally:
            app.stop()
    ratio = (on["latency_ms_p50"] / off["latency_ms_p50"]
             if on["latency_ms_p50"] and off["latency_ms_p50"] else None)
    print("| panels | drawn fps (median / lowest) | frame age p50 | pose Hz | "
          "pose -> command p50 / p99 | loop Hz |")
    print("|---|---|---|---|---|---|")
    for name, r in (("on", on), ("off (?video=0)", off)):
        print(f"| {name} | {r['xr_video_fps']} / {r['xr_video_fps_lowest']} | "
              f"{r['xr_video_age_ms_p50']} ms | {r['pose_hz']} | {r['latency_ms_p50']} / "
              f"{r['latency_ms_p99']} ms | {r['loop_hz']} |")
    if ratio is not None:
        print(f"pose -> command p50 with the panels on: {ratio:.2f}x the figure without")
    record = {"benchmark": "xr_video", "seconds": args.seconds, "video_on": on,
              "video_off": off, "latency_p50_ratio": ratio, "machine": machine_info(),
              "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps(record))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
