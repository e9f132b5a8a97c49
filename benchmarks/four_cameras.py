"""Four cameras recorded for ten minutes: a camera node with four synthetic 640x480 cameras
at 30 fps on the bus (its own process, JPEG 90, as `robograsp camera-node` publishes), and
the app (`teleop-app --robot sim --cameras zenoh --device-option cameras=...`, in this
process) recording them at 30 fps in one-minute episodes.

    python -m benchmarks.four_cameras [--minutes 10] [--episode-seconds 60]

Per episode: steps recorded against 30 x its length, the recorder's dropped frames, each
camera's repeated images (a snapshot that found nothing new from that camera) and the
frames each camera has in the saved file. Every 10 s: the app's and the node's resident
memory and CPU. Each episode is read back, counted and deleted (the disk stays flat;
memory is what is measured). Prints a table and a JSON line; all traffic on loopback.
"""

from __future__ import annotations

import robograsp  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np

from benchmarks.bus import H, W, SyntheticCameras
from benchmarks.common import machine_info
from robograsp.bus.protocol import Keys
from robograsp.bus.session import BusConfig, open_session

CAMERAS = ("front", "wrist", "left", "top")
FPS = 30.0


def _node(endpoint: str, prefix: str) -> None:
    from robograsp.nodes.camera_node import CameraNode, CameraNodeConfig

    session = open_session(BusConfig.node(prefix, connect=(endpoint,)))
    node = CameraNode(session, Keys(prefix), SyntheticCameras(CAMERAS), CameraNodeConfig(FPS, 90))
    node.start()
    sys.stdin.read()  # until the parent closes our stdin
    node.stop()
    session.close()


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rss_mb(pid: int) -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _cpu_s(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run(minutes: float, episode_s: float, tmp: Path) -> dict[str, object]:
    from robograsp.data.reader import EpisodeReader
    from teleop_app.app import TeleopApp
    from teleop_app.config import AppConfig

    endpoint = f"tcp/127.0.0.1:{_port()}"
    prefix = f"bench-{uuid.uuid4().hex[:8]}"
    app = TeleopApp(AppConfig(
        sim=True, task="pick_big", xr_http=True, port=_port(), xr_port=_port(),
        out=tmp / "rec", cert_dir=tmp / "certs", fps=FPS, image_width=W, image_height=H,
        cameras="zenoh", device_options=(("cameras", ",".join(CAMERAS)),),
        bus=BusConfig(prefix, listen=(endpoint,))))
    app.start(dashboard=False)
    node = subprocess.Popen([sys.executable, "-m", "benchmarks.four_cameras", "--node",
                             endpoint, prefix], stdin=subprocess.PIPE)
    samples: list[dict[str, float]] = []
    stop = threading.Event()

    def sample() -> None:
        t0 = time.monotonic()
        cpu0 = (_cpu_s(os.getpid()), _cpu_s(node.pid))
        while not stop.wait(10.0):
            t = time.monotonic() - t0
            cpu = (_cpu_s(os.getpid()), _cpu_s(node.pid))
            samples.append({"t_s": round(t, 1), "app_rss_mb": round(_rss_mb(os.getpid()), 1),
                            "node_rss_mb": round(_rss_mb(node.pid), 1),
                            "app_cpu": round((cpu[0] - cpu0[0]) / 10.0, 3),
                            "node_cpu": round((cpu[1] - cpu0[1]) / 10.0, 3)})
            cpu0 = cpu

    episodes: list[dict[str, object]] = []
    try:
        deadline = time.monotonic() + 60.0
        while not all(app.rig.link_status().get(f"camera/{c}", {}).get("ready")
                      for c in CAMERAS):
            if time.monotonic() > deadline or node.poll() is not None:
                raise RuntimeError(f"the cameras did not come up: {app.rig.link_status()}")
            time.sleep(0.2)
        time.sleep(2.0)  # past the first frames
        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        n = max(1, int(round(minutes * 60.0 / episode_s)))
        for i in range(n):
            rec0, repeats0 = app.recorder.status(), dict(app.rig.repeats)
            app.start_recording()
            t0 = time.monotonic()
            time.sleep(episode_s)
            path = app.stop_and_save("success")
            seconds = time.monotonic() - t0
            status = app.recorder.status()
            per_camera = {}
            if path is not None:
                with EpisodeReader(path) as reader:
                    per_camera = {c: reader.num_images(c) if c in reader.camera_names
                                  else 0 for c in CAMERAS}
                    steps = len(reader)
                path.unlink()
            else:
                steps = 0
            episodes.append({
                "episode": i, "seconds": round(seconds, 2), "steps": steps,
                "expected": int(FPS * episode_s),
                "dropped": status.dropped - (rec0.dropped if not rec0.recording else 0),
                "repeats": {c: app.rig.repeats.get(c, 0) - repeats0.get(c, 0)
                            for c in CAMERAS},
                "frames_in_file": per_camera})
            print(f"episode {i}: {steps} steps of ~{int(FPS * episode_s)}, "
                  f"{episodes[-1]['dropped']} dropped, repeats {episodes[-1]['repeats']}",
                  flush=True)
    finally:
        stop.set()
        if node.stdin is not None:
            node.stdin.close()
        try:
            node.wait(timeout=10)
        except subprocess.TimeoutExpired:
            node.kill()
        app.stop()
    return {"episodes": episodes, "samples": samples}


def markdown(result: dict[str, object]) -> str:
    eps = result["episodes"]
    samples = result["samples"]
    steps = sum(e["steps"] for e in eps)
    expected = sum(e["expected"] for e in eps)
    dropped = sum(e["dropped"] for e in eps)
    repeats = {c: sum(e["repeats"][c] for e in eps) for c in CAMERAS}
    rss = [s["app_rss_mb"] for s in samples]
    lines = [f"{len(eps)} episodes, {steps} steps recorded of ~{expected} "
             f"({len(CAMERAS)} cameras {W}x{H} at {FPS:.0f} fps), {dropped} dropped by the "
             f"recorder; repeated images per camera: {repeats}."]
    if rss:
        lines.append(f"App resident memory: {rss[0]:.0f} MB at the first sample, "
                     f"{rss[-1]:.0f} MB at the last, max {max(rss):.0f} MB; app CPU "
                     f"{np.mean([s['app_cpu'] for s in samples]):.2f} cores, camera node "
                     f"{np.mean([s['node_cpu'] for s in samples]):.2f} cores on average.")
    return "\n".join(lines)


def main() -> int:
    if len(sys.argv) == 4 and sys.argv[1] == "--node":
        _node(sys.argv[2], sys.argv[3])
        return 0
    parser = argparse.ArgumentParser(prog="python -m benchmarks.four_cameras")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--episode-seconds", type=float, default=60.0)
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = parser.parse_args()
    machine = machine_info()
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        result = run(args.minutes, args.episode_seconds, Path(tmp))
    machine["loadavg_1min"] = [load_before, os.getloadavg()[0]]
    result["machine"] = machine
    print(markdown(result))
    print(json.dumps(result))
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
