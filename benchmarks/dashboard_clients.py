"""Does watching cost control? The control loop's rate and timing with 0, 1 and 5 headless
Chromium dashboard tabs open (`python -m benchmarks.dashboard_clients [--seconds 15]`).

`teleop-app --sim` runs in its own process (cameras at 30 fps, dashboard on) while a headset
streams XR frames at 120 Hz with the clutch held over the real WebSocket, so the loop is
doing real work; each tab renders the twin in 3D (SwiftShader) and both camera feeds.
After the tabs have loaded, /api/status is sampled every second for `--seconds`: loop rate,
tick lateness p99 and pose -> command latency p99. Meanwhile a reference thread alone in
its own process (benchmarks/rt_probe.py, same rate and priority) counts its own late
wake-ups: what the machine, not the app, costs a real-time thread. The loop runs in its own
process (the app's default); `--loop-in-process` measures it as a thread of the app, as it
was before. Prints a markdown table and one JSON line.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np

from benchmarks.common import machine_info
from tests.reliability.apps import AppProcess
from tests.reliability.soak import circle_frame

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking"]
CLIENTS = (0, 1, 5)


class Headset(threading.Thread):
    """XR frames at 120 Hz on its own thread and event loop, until stopped."""

    def __init__(self, base: str) -> None:
        super().__init__(daemon=True)
        self.base = base
        self.stopping = threading.Event()

    def run(self) -> None:
        asyncio.run(self._stream())

    async def _stream(self) -> None:
        async with aiohttp.ClientSession() as s, s.ws_connect(f"{self.base}/ws") as ws:
            start, k = time.monotonic(), 0
            while not self.stopping.is_set():
                await ws.send_str(circle_frame(k, time.monotonic() - start))
                k += 1
                await asyncio.sleep(max(0.0, start + k / 120.0 - time.monotonic()))


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (all its threads) so far [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _start_probe(seconds: float, priority: int) -> subprocess.Popen[str]:
    """The reference thread (benchmarks/rt_probe.py) over the same window."""
    return subprocess.Popen(
        [sys.executable, "-m", "benchmarks.rt_probe", "--seconds", str(seconds),
         "--priority", str(priority)], stdout=subprocess.PIPE, text=True,
        cwd=Path(__file__).resolve().parents[1])


def _sample(app: AppProcess, seconds: float, priority: int = 10) -> dict[str, float]:
    probe = _start_probe(seconds, priority)
    rows = []
    first = app.status()
    loop_pid = first["loop_pid"]  # None: the loop is a thread of the app (--loop-in-process)
    cpu0, t0 = _cpu_seconds(app.pid), time.monotonic()
    loop_cpu0 = _cpu_seconds(loop_pid) if loop_pid else 0.0
    skipped0 = first["loop_skipped_slots"]
    for _ in range(int(seconds)):
        time.sleep(1.0)
        s = app.status()
        rows.append((s["loop_hz"], s["loop_jitter_ms_p99"], s["latency_ms_p99"],
                     s["pose_hz"], s["loop_tick_ms_p99"], s["loop_link_ms_p99"]))
    arr = np.array(rows)
    elapsed = time.monotonic() - t0
    app_cpu = (_cpu_seconds(app.pid) - cpu0) / elapsed
    loop_cpu = (_cpu_seconds(loop_pid) - loop_cpu0) / elapsed if loop_pid else 0.0
    reference = json.loads(probe.communicate(timeout=seconds + 30)[0])
    return {"app_cpu_percent": 100.0 * app_cpu,
            "loop_process_cpu_percent": 100.0 * loop_cpu,
            "link_ms_p99_median": float(np.median(arr[:, 5])),
            "loop_hz_median": float(np.median(arr[:, 0])),
            "loop_hz_min": float(arr[:, 0].min()),
            "jitter_ms_p99_median": float(np.median(arr[:, 1])),
            "latency_ms_p99_median": float(np.median(arr[:, 2])),
            "pose_hz_median": float(np.median(arr[:, 3])),
            "tick_ms_p99_median": float(np.median(arr[:, 4])),
            "skipped_slots_per_s": (s["loop_skipped_slots"] - skipped0) / elapsed,
            "reference_late_per_s": reference["over_a_period_per_s"],
            "reference_late_ms_p99": reference["late_ms_p99"],
            "reference_late_ms_max": reference["late_ms_max"]}


def _browser_executable(nice: int, tmp: Path) -> str:
    """Chromium, or a wrapper that starts it at a lower priority (`nice`), which stands in
    for browsers on other machines: the app then pays only for serving them."""
    if nice == 0:
        return "/usr/bin/chromium"
    wrapper = tmp / "chromium-niced"
    wrapper.write_text(f'#!/bin/sh\nexec nice -n {nice} /usr/bin/chromium "$@"\n')
    wrapper.chmod(0o755)
    return str(wrapper)


def run(seconds: float, nice: int = 0, loop_priority: int = 10,
        in_process: bool = False) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    results: dict[str, Any] = {"loop": "app thread" if in_process else "own process"}
    extra = ("--loop-priority", str(loop_priority)) + (
        ("--loop-in-process",) if in_process else ())
    with tempfile.TemporaryDirectory() as tmp:
        app = AppProcess(Path(tmp), Path(tmp) / "rec", fps=30.0, extra_args=extra)
        results["loop_scheduling"] = app.wait_for(
            lambda s: s["loop_scheduling"] != "not started")["loop_scheduling"]
        headset = Headset(app.base)
        headset.start()
        try:
            with sync_playwright() as pw:
                browser = pw.chromium.launch(
                    executable_path=_browser_executable(nice, Path(tmp)), headless=True,
                    args=CHROMIUM_ARGS)
                pages: list[Any] = []
                for n in CLIENTS:
                    while len(pages) < n:
                        page = browser.new_context(viewport={"width": 1280,
                                                             "height": 900}).new_page()
                        page.goto(f"http://127.0.0.1:{app.port}/")
                        page.get_by_role("button", name="Start recording").wait_for(
                            state="visible", timeout=60_000)
                        pages.append(page)
                    time.sleep(3.0)  # tabs settled, status windows refreshed
                    results[str(n)] = _sample(app, seconds, loop_priority)
                    print(f"{n} tabs: {results[str(n)]}", flush=True)
                browser.close()
        finally:
            headset.stopping.set()
            headset.join(timeout=5)
            app.stop()
    return results


def markdown(results: dict[str, Any]) -> str:
    lines = [("| dashboard tabs | app CPU (of one core) | loop process CPU | "
              "loop rate median (min) | tick lateness p99 | tick work p99 | skipped slots | "
              "reference thread late | pose → command p99 | loop → robot p99 | pose rate |"),
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for n, r in results.items():
        if not isinstance(r, dict):
            continue
        lines.append(f"| {n} | {r['app_cpu_percent']:.0f} % | "
                     f"{r['loop_process_cpu_percent']:.0f} % | {r['loop_hz_median']:.0f} Hz "
                     f"({r['loop_hz_min']:.0f}) | {r['jitter_ms_p99_median']:.2f} ms | "
                     f"{r['tick_ms_p99_median']:.2f} ms | {r['skipped_slots_per_s']:.1f}/s | "
                     f"{r['reference_late_per_s']:.2f}/s | "
                     f"{r['latency_ms_p99_median']:.2f} ms | {r['link_ms_p99_median']:.2f} ms | "
                     f"{r['pose_hz_median']:.0f} Hz |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.dashboard_clients")
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--nice", type=int, default=0,
                        help="run Chromium at this nice level (browsers elsewhere)")
    parser.add_argument("--loop-priority", type=int, default=10,
                        help="teleop-app --loop-priority (0: normal scheduling)")
    parser.add_argument("--loop-in-process", action="store_true",
                        help="teleop-app --loop-in-process: the loop as a thread of the app "
                             "(the layout before the loop had a process of its own)")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    results = run(args.seconds, args.nice, args.loop_priority, args.loop_in_process)
    machine = machine_info()
    machine["loadavg_1min"] = [load, os.getloadavg()[0]]
    print(f"control loop: {results['loop']}, {results['loop_scheduling']}; browsers at "
          f"nice {args.nice}")
    print(markdown(results))
    print(json.dumps({"dashboard_clients": results, "browser_nice": args.nice,
                      "machine": machine}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
