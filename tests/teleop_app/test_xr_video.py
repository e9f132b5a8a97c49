"""`/video`, the cameras for the headset (teleop_app/server/xr_video.py), spoken to as a
page does and as a hostile page would: frame sets decode to every camera at its size, the
next one comes only after the answer (never a queue), and a malformed answer ends that
stream without touching the pose stream."""

from __future__ import annotations

import asyncio
import json
import struct
import time
from typing import Any

import aiohttp
import cv2
import numpy as np

from teleop_app.app import TeleopApp
from tests.teleop_app.conftest import run_async


def _parse(payload: bytes) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    (n,) = struct.unpack(">I", payload[:4])
    head = json.loads(payload[4:4 + n])
    images, offset = {}, 4 + n
    for name, size, _w, _h in head["cameras"]:
        jpeg = np.frombuffer(payload[offset:offset + size], np.uint8)
        images[name] = cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
        offset += size
    assert offset == len(payload)
    return head, images


def test_frame_sets_come_one_at_a_time_and_bad_answers_end_the_stream(app: TeleopApp) -> None:
    url = f"http://127.0.0.1:{app.cfg.xr_port}/video"

    async def scenario() -> dict[str, Any]:
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(url) as ws:
                first = await ws.receive(timeout=10.0)
                head, images = _parse(first.data)
                w, h = app.rig.image_size("front")
                assert set(images) == set(app.rig.camera_names)
                assert all(im.shape == (h, w, 3) for im in images.values())
                # Unanswered, nothing more comes (no queue) for longer than frames arrive.
                try:
                    extra = await ws.receive(timeout=0.6)
                    raise AssertionError(f"a second frame set before the answer: {extra}")
                except asyncio.TimeoutError:
                    pass
                ids = [head["id"]]
                for _ in range(5):
                    await ws.send_str(json.dumps({"type": "drawn", "id": ids[-1]}))
                    msg = await ws.receive(timeout=10.0)
                    ids.append(_parse(msg.data)[0]["id"])
                assert ids == sorted(set(ids)), ids  # always newer frames
                await asyncio.sleep(0.3)
                status = app.status()
                await ws.send_str("{not json")  # a hostile answer: the stream ends
                closed = await ws.receive(timeout=5.0)
                assert closed.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED,
                                       aiohttp.WSMsgType.CLOSING), closed
            async with s.ws_connect(url) as ws:  # oversized: refused by size, app unharmed
                await ws.receive(timeout=10.0)
                await ws.send_str("x" * 100_000)
                closed = await ws.receive(timeout=5.0)
                assert closed.type != aiohttp.WSMsgType.BINARY, closed
            return status

    status = run_async(asyncio.wait_for(scenario(), 60.0))
    assert status["xr_video_clients"] == 1 and status["xr_video_fps"] > 0, status
    assert status["xr_video_age_ms_p50"] is not None, status
    time.sleep(0.2)
    after = app.status()
    assert after["xr_video_clients"] == 0 and after["xr_video_fps"] is None, after
