"""Zenoh bus benchmark: cross-process latency of joint commands, camera frame throughput.

    python -m benchmarks.bus [--seconds 10]

Everything runs on loopback, with one process per node as in the lab:
  echo      a minimal arm node in a subprocess that answers each ArmCommand with an ArmState
            carrying its seq: command -> state round trip of the protocol itself (encode,
            zenoh, decode, both ways), at the app's 200 Hz command rate.
  sim arm   `robograsp arm-node --sim` (state at its default 100 Hz): each command -> the
            first state that reports it (or a later one) applied, which includes waiting
            for the node's next state slot (up to 10 ms).
  cameras   a CameraNode in a subprocess with two synthetic 640x480 cameras at 30 fps (JPEG
            quality 90): frames received per second, bytes, and the CPU cost of the node
            (capture + JPEG encode + publish) and of the receiver (decode every frame).
Prints a JSON line with every figure.
"""

from __future__ import annotations

import robograsp  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)

import argparse
import json
import os
import subprocess
import sys
import threading
import time
import uuid

import numpy as np

from robograsp.bus.protocol import ArmCommand, ArmState, CameraFrame, Keys
from robograsp.bus.receiver import Inbox, Presence
from robograsp.bus.session import BusConfig, open_session
from robograsp.hardware.camera import CameraImage, CameraSource
from robograsp.nodes.camera_node import CameraNode, CameraNodeConfig, decode_jpeg

N_JOINTS = 6
W, H = 640, 480


def _cpu_seconds(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class SyntheticCameras(CameraSource):
    """Cameras of smooth gradients plus sensor-like noise (JPEG size like a render), a
    different frame per camera and capture; two by default."""

    def __init__(self, names: tuple[str, ...] = ("front", "wrist")) -> None:
        self.camera_names = names
        rng = np.random.default_rng(0)
        yy, xx = np.mgrid[0:H, 0:W]
        base = np.stack([xx * 255 // W, yy * 255 // H, (xx + yy) * 127 // (W + H)], -1)
        self._frames = [np.clip(base + rng.normal(0, 4, base.shape), 0, 255).astype(np.uint8)
                        for _ in range(8)]
        self._i = 0
        self._k = np.array([[500.0, 0, W / 2], [0, 500.0, H / 2], [0, 0, 1]])

    def start(self) -> None:
        pass

    def stop(self) -> None:
        pass

    def capture(self) -> list[CameraImage]:
        self._i += 1
        return [CameraImage(c, self._frames[(self._i + j) % 8], self._k, time.time())
                for j, c in enumerate(self.camera_names)]


def _worker(kind: str, endpoint: str, prefix: str) -> None:
    keys = Keys(prefix)
    session = open_session(BusConfig.node(prefix, connect=(endpoint,)))
    stop = threading.Event()
    if kind == "echo":
        pub = session.declare_publisher(keys.arm_state("bench"), express=True)

        def answer(cmd: ArmCommand) -> None:
            pub.put(ArmState(cmd.q, cmd.gripper, cmd.seq, time.time(), cmd.seq).encode())
        inbox = Inbox(session, keys.arm_command("bench"),
                      lambda raw: ArmCommand.decode(raw, N_JOINTS), answer)
        token = session.liveliness().declare_token(keys.arm_alive("bench"))  # noqa: F841 - kept alive
        sys.stdin.read()  # until the parent closes our stdin
        token.undeclare()
        inbox.close()
    else:
        node = CameraNode(session, keys, SyntheticCameras(), CameraNodeConfig(30.0, 90))
        node.start()
        sys.stdin.read()  # until the parent closes our stdin
        node.stop()
    stop.set()
    session.close()


def _round_trips(session, keys: Keys, arm: str, seconds: float, rate: float = 200.0,
                 node_pid: int | None = None, cpu: dict | None = None
                 ) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Round-trip times [ms]; with `cpu`, also fills in the CPU cost of the sending loop:
    this process (publishing + receiving states) and the node `node_pid`, in percent of one
    core over the timed window."""
    sent: dict[int, float] = {}
    rtt: list[float] = []
    last = [-1]

    def on_state(state: ArmState) -> None:
        # Every command up to the one this state reports applied is answered now: a command
        # superseded before the node's next state slot counts with its full wait.
        now = time.perf_counter()
        for seq in range(last[0] + 1, state.command_seq + 1):
            if seq in sent:
                rtt.append(now - sent[seq])
        last[0] = max(last[0], state.command_seq)
    inbox = Inbox(session, keys.arm_state(arm), ArmState.decode, on_state)
    presence = Presence(session, keys.arm_alive(arm))
    deadline = time.monotonic() + 60
    while not presence.alive():
        if time.monotonic() > deadline:
            raise SystemExit(f"no liveliness token from {arm}")
        time.sleep(0.05)
    time.sleep(0.5)  # let the subscriptions settle before timing
    latest = inbox.latest()
    q = latest.message.q if latest is not None else np.zeros(N_JOINTS)
    presence.close()
    pub = session.declare_publisher(keys.arm_command(arm), express=True)
    n = int(seconds * rate)
    t0 = time.perf_counter()
    own0 = time.process_time()
    node0 = _cpu_seconds(node_pid) if node_pid else 0.0
    for seq in range(n):
        sent[seq] = time.perf_counter()
        pub.put(ArmCommand(q, 0.0, seq, time.time()).encode())
        delay = t0 + (seq + 1) / rate - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    if cpu is not None:
        wall = time.perf_counter() - t0
        cpu["app_cpu_percent"] = round(100 * (time.process_time() - own0) / wall, 1)
        if node_pid:
            cpu["node_cpu_percent"] = round(100 * (_cpu_seconds(node_pid) - node0) / wall, 1)
    time.sleep(0.2)
    inbox.close()
    pub.undeclare()
    return np.array(rtt) * 1000.0


def _stats(ms: np.ndarray, sent: int) -> dict[str, float]:
    return {"p50_ms": round(float(np.percentile(ms, 50)), 3),
            "p99_ms": round(float(np.percentile(ms, 99)), 3),
            "max_ms": round(float(ms.max()), 3), "answered": int(ms.size), "sent": sent}


def _spawn(args: list[str]) -> subprocess.Popen[bytes]:
    return subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--worker", choices=["echo", "cameras"], help=argparse.SUPPRESS)
    p.add_argument("--endpoint", help=argparse.SUPPRESS)
    p.add_argument("--prefix", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        _worker(args.worker, args.endpoint, args.prefix)
        return
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    endpoint, prefix = f"tcp/127.0.0.1:{port}", f"bench-{uuid.uuid4().hex[:8]}"
    keys = Keys(prefix)
    session = open_session(BusConfig(prefix, listen=(endpoint,)))
    me = [sys.executable, "-m", "benchmarks.bus", "--endpoint", endpoint, "--prefix", prefix]
    out: dict[str, object] = {"seconds": args.seconds, "load_before": os.getloadavg()[0]}
    try:
        echo = _spawn([*me, "--worker", "echo"])
        cpu: dict[str, float] = {}
        ms = _round_trips(session, keys, "bench", args.seconds, node_pid=echo.pid, cpu=cpu)
        out["echo_round_trip"] = {**_stats(ms, int(args.seconds * 200)), **cpu}
        echo.communicate(timeout=10)

        arm = subprocess.Popen([sys.executable, "-m", "robograsp.cli", "arm-node", "--sim",
                                "--task", "pick_big", "--name", "bench", "--zenoh-connect",
                                endpoint, "--zenoh-prefix", prefix],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        cpu = {}
        ms = _round_trips(session, keys, "bench", args.seconds, node_pid=arm.pid, cpu=cpu)
        out["sim_arm_command_to_state"] = {**_stats(ms, int(args.seconds * 200)), **cpu}
        arm.terminate()
        arm.wait(timeout=10)

        cams = _spawn([*me, "--worker", "cameras"])
        counts = {"front": 0, "wrist": 0}
        sizes: list[int] = []
        decode_s = [0.0]

        def on_frame(frame: CameraFrame) -> None:
            t = time.process_time()
            decode_jpeg(frame.data)
            decode_s[0] += time.process_time() - t
            counts[frame.camera] += 1
            sizes.append(len(frame.data))
        inbox = Inbox(session, keys.camera_frame_any(), CameraFrame.decode, on_frame)
        while sum(counts.values()) < 30:
            time.sleep(0.05)
        c0, n0, cpu0, t0 = dict(counts), len(sizes), _cpu_seconds(cams.pid), time.monotonic()
        decode0 = decode_s[0]
        time.sleep(args.seconds)
        dt = time.monotonic() - t0
        out["cameras"] = {
            "size": f"{W}x{H}", "target_fps": 30, "cameras": 2,
            "fps": {c: round((counts[c] - c0[c]) / dt, 1) for c in counts},
            "jpeg_kb_mean": round(float(np.mean(sizes[n0:])) / 1024, 1),
            "node_cpu_percent": round(100 * (_cpu_seconds(cams.pid) - cpu0) / dt, 1),
            "receiver_decode_cpu_percent": round(100 * (decode_s[0] - decode0) / dt, 1),
            "rejected": inbox.rejected,
        }
        inbox.close()
        cams.communicate(timeout=10)
    finally:
        session.close()
    out["load_after"] = os.getloadavg()[0]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
