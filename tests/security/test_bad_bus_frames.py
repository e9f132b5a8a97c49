"""A bus peer sending hostile camera frames: the app (sim arm, camera rig on the bus) counts
and drops each, its camera-rig thread keeps running, the last good image stays on screen,
status shows the count and the next good frame is shown. The peer is a real zenoh session
on loopback with a valid envelope and its own liveliness token, as a camera node has."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from robograsp.bus.protocol import CameraFrame, Keys
from robograsp.bus.session import BusConfig, open_session
from robograsp.nodes.camera_node import encode_jpeg
from teleop_app.app import TeleopApp
from tests.security.test_hostile_files import _segment, lying_jpeg
from tests.teleop_app.conftest import free_port, start_app

RED, BLUE = (200, 30, 30), (30, 30, 200)


def wait_for(predicate: Callable[[], bool], what: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


@pytest.fixture
def app_and_peer(tmp_path: Path) -> Iterator[tuple[TeleopApp, zenoh.Session, Keys]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = f"test-{uuid.uuid4().hex[:12]}"
    app = start_app(tmp_path, cameras="zenoh", bus=BusConfig(prefix, listen=(endpoint,)))
    peer = open_session(BusConfig.node(prefix, connect=(endpoint,)))
    try:
        yield app, peer, Keys(prefix)
    finally:
        peer.close()
        app.stop()


def test_bad_frames_are_counted_and_dropped(app_and_peer) -> None:  # type: ignore[no-untyped-def]
    app, peer, keys = app_and_peer
    w, h = app.rig.image_size("front")
    k = app.robot.twin.intrinsics("front")
    seq = iter(range(1000))

    def frame(data: bytes, width: int = w, height: int = h, encoding: str = "jpeg",
              **extra: float) -> bytes:
        return CameraFrame("front", encoding, width, height, data, k, next(seq), time.time(),
                           **extra).encode()  # type: ignore[arg-type]

    def solid(colour: tuple[int, int, int], width: int = w, height: int = h) -> bytes:
        return encode_jpeg(np.full((height, width, 3), colour, np.uint8), 90)

    def shown() -> np.ndarray:
        snapshot = app.rig.latest()
        assert snapshot is not None
        return snapshot.images["front"]

    def showing(colour: tuple[int, int, int]) -> bool:
        image = shown()
        return image.shape == (h, w, 3) and bool(np.abs(image.mean((0, 1)) - colour).max() < 8)

    def front() -> dict:
        return app.status()["nodes"]["camera/front"]

    def streaming(colour: tuple[int, int, int]) -> Callable[[], bool]:
        def live() -> bool:  # as a camera does: a fresh good frame on every poll
            pub.put(frame(solid(colour)))
            return showing(colour) and bool(front()["ready"])
        return live

    token = peer.liveliness().declare_token(keys.camera_alive("front"))
    # BLOCK: zenoh never drops one of these frames, so every one is counted.
    pub = peer.declare_publisher(keys.camera_frame("front"),
                                 congestion_control=zenoh.CongestionControl.BLOCK)
    try:
        wait_for(streaming(RED), "the camera to show live")
        assert app.status()["camera_bad_frames"] == 0

        no_scan = (b"\xff\xd8" + _segment(0xC0, b"\x08" + h.to_bytes(2, "big")
                                          + w.to_bytes(2, "big") + b"\x01\x01\x11\x00")
                   + b"\xff\xd9")  # a frame header that agrees, and no image data
        wrong_length = frame(solid(RED)) + b"\x00"  # payload one byte past its "bytes"
        attacks = [
            (frame(lying_jpeg(40000, 40000)), "JPEG header says 40000x40000, but 320x240"),
            (frame(lying_jpeg(8192, 8192), 8192, 8192), "would decode to 192 MiB"),
            (frame(solid(RED, 16, 16), 16, 16), "is 16x16; this camera streams 320x240"),
            (frame(no_scan), "not a decodable JPEG"),
            (frame(b"GIF89a" + bytes(64)), "not a JPEG"),
            (wrong_length, "bytes: header says"),
            (frame(bytes(10), encoding="z16", depth_scale=0.001), "z16 frame of 320x240 needs"),
            (frame(bytes(w * h * 2), encoding="z16", depth_scale=0.001),
             "is z16, not a colour encoding"),
        ]
        for count, (payload, reason) in enumerate(attacks, start=1):
            pub.put(payload)
            wait_for(lambda: app.status()["camera_bad_frames"] == count, reason)  # noqa: B023
            status = app.status()
            assert reason in status["camera_last_bad_frame"], status["camera_last_bad_frame"]
            assert status["nodes"]["camera/front"]["bad_frames"] == count
            assert reason in status["nodes"]["camera/front"]["last_bad_frame"]
            assert showing(RED)  # dropped: the last good frame stays on screen
        assert app.rig._thread is not None and app.rig._thread.is_alive()

        # Only bad frames for a while: the camera is no longer shown as live.
        sent = len(attacks)

        def flood() -> bool:
            nonlocal sent
            pub.put(frame(lying_jpeg(40000, 40000)))
            sent += 1
            return not front()["ready"]
        wait_for(flood, "the camera to show stale under a flood of bad frames")
        wait_for(lambda: app.status()["camera_bad_frames"] == sent, "every flood frame counted")

        wait_for(streaming(BLUE), "good frames after the bad ones, the camera live again")
        assert app.status()["camera_bad_frames"] == sent
        assert app.rig._thread.is_alive()
    finally:
        pub.undeclare()
        token.undeclare()
