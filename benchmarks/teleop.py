"""Teleop benchmarks: XR message -> joint command latency, control-loop jitter, dashboard
update rate, and recording two cameras at 30 fps. Runs the real app on the twin and a
real WebSocket client (`python -m benchmarks.teleop [--quick]`, also part of make bench)."""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import tempfile
import time
from pathlib import Path

import aiohttp
import numpy as np

import robograsp  # noqa: F401  (offscreen GL before mujoco)
from benchmarks.common import machine_info
from teleop_app.app import TeleopApp
from teleop_app.config import AppConfig


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _frame(seq: int, pos: list[float], squeeze: float) -> str:
    return json.dumps({"v": 1, "type": "xr_frame", "seq": seq, "t": time.monotonic() * 1000.0,
                       "head": {"p": [0, 1.6, 0], "q": [0, 0, 0, 1]},
                       "controllers": {"right": {"p": pos, "q": [0, 0, 0, 1],
                                                 "buttons": [0, squeeze, 0, 0, 0, 0]}}})


async def _stream(app: TeleopApp, rate: float, seconds: float) -> None:
    url = f"http://127.0.0.1:{app.cfg.xr_port}/ws"
    async with aiohttp.ClientSession() as session, session.ws_connect(url) as ws:
        n = int(rate * seconds)
        start = time.monotonic()
        for k in range(n):
            # A slow circle with the clutch held, so every frame moves the target.
            a = 2 * np.pi * k / (rate * 4.0)
            pos = [0.05 * np.cos(a), 1.2 + 0.05 * np.sin(a), -0.3]
            await ws.send_str(_frame(k, pos, 1.0))
            delay = start + (k + 1) / rate - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)


def _app(tmp: Path, fps: float, dashboard: bool, pose_ticks: bool = True) -> TeleopApp:
    app = TeleopApp(AppConfig(task="pick_big", xr_http=True, port=_port(), xr_port=_port(),
                              out=tmp / "rec", cert_dir=tmp / "certs", fps=fps,
                              pose_ticks=pose_ticks))
    app.start(dashboard=dashboard)
    return app


def bench_latency(tmp: Path, seconds: float, pose_ticks: bool = True) -> dict[str, object]:
    """pose_ticks=False: each pose waits for the loop's next slot (before issue 21)."""
    results: dict[str, object] = {}
    app = _app(tmp, fps=10.0, dashboard=True, pose_ticks=pose_ticks)
    try:
        for rate in (90.0, 120.0):
            updates0, t0 = app.dashboard.scene_updates, time.monotonic()
            asyncio.run(_stream(app, rate, seconds))
            elapsed = time.monotonic() - t0
            # The loop's own windows: the last 500 poses, the last 2000 ticks.
            status = app.loop.status()
            results[f"{rate:.0f}hz"] = {
                "messages": int(rate * seconds),
                "latency_ms_p50": status.latency_ms_p50,
                "latency_ms_p99": status.latency_ms_p99,
                "link_ms_p99": status.link_ms_p99,
                # Arrival on the server -> robot.command returned: the end-to-end figure.
                "pose_to_command_ms_p50": status.pose_to_command_ms_p50,
                "pose_to_command_ms_p99": status.pose_to_command_ms_p99,
                "poses_answered": status.poses_answered,
                "loop_hz": status.loop_hz,
                "loop_jitter_ms_p99": status.jitter_ms_p99,
                "dashboard_hz": (app.dashboard.scene_updates - updates0) / elapsed,
                "pose_hz": app.xr.rate.rate(),
            }
    finally:
        app.stop()
    return results


def bench_recording(tmp: Path, seconds: float) -> dict[str, object]:
    app = _app(tmp, fps=30.0, dashboard=False)
    try:
        time.sleep(1.0)
        app.start_recording()
        time.sleep(seconds)
        status = app.recorder.status()
        path = app.stop_and_save("success")
        size = path.stat().st_size if path else 0
        return {"fps": 30.0, "cameras": len(app.rig.camera_names), "seconds": seconds,
                "frames": status.frames, "dropped": status.dropped,
                "expected_frames": int(30 * seconds), "render_ms": app.rig.capture_ms,
                "mb_per_s": size / 1e6 / seconds}
    finally:
        app.stop()


def markdown(latency: dict[str, object], recording: dict[str, object]) -> str:
    lines = ["| pose handling | input rate | pose → robot.command p50 | p99 | loop rate | "
             "loop jitter p99 | dashboard 3D updates |", "|---|---|---|---|---|---|---|"]
    for mode, runs in latency.items():
        if not isinstance(runs, dict):
            continue
        for rate, r in runs.items():
            lines.append(
                f"| {mode} | {rate} | {r['pose_to_command_ms_p50']:.2f} ms | "
                f"{r['pose_to_command_ms_p99']:.2f} ms | {r['loop_hz']:.0f} Hz | "
                f"{r['loop_jitter_ms_p99']:.2f} ms | {r['dashboard_hz']:.1f} Hz |")
    lines += ["", f"Recording {recording['cameras']} cameras at {recording['fps']:.0f} fps "
              f"(320x240) for {recording['seconds']:.0f} s: {recording['frames']} steps "
              f"recorded of ~{recording['expected_frames']}, {recording['dropped']} dropped, "
              f"{recording['mb_per_s']:.2f} MB/s."]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.teleop")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    seconds = 3.0 if args.quick else 10.0
    machine = machine_info()
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        # The same run, both ways: answered at once (the default) and at the next slot.
        latency = {"at once": bench_latency(Path(tmp), seconds, pose_ticks=True),
                   "next slot": bench_latency(Path(tmp), seconds, pose_ticks=False)}
        recording = bench_recording(Path(tmp), seconds)
    # 1-min load average before and after: other processes on the machine skew timings.
    machine["loadavg_1min"] = [load_before, os.getloadavg()[0]]
    print(markdown(latency, recording))
    print(json.dumps({"latency": latency, "recording": recording, "machine": machine}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
