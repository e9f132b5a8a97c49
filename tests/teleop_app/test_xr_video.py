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


def test_prompt_at_from_the_operator_only_and_malformed_ones_refused(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The headset's pointing message, as a hostile or a watching client sends it: bad
    fields are refused and counted, a watcher's is ignored, the operator's sets the prompt
    to the item under the point."""
    from tests.teleop_app.conftest import start_app

    app = start_app(tmp_path, task="pick_goods")
    try:
        url = f"http://127.0.0.1:{app.cfg.xr_port}/ws?client=headset"
        for _ in range(100):
            if app.rig.latest() is not None:
                break
            time.sleep(0.05)
        names = list(app.robot.twin.task.class_names)
        item = next(b for b in app.rig.latest().object_boxes if b[5] > 0)

        def point(x: Any, y: Any, **extra: Any) -> str:
            return json.dumps({"v": 1, "type": "prompt_at", "camera": "front", "x": x, "y": y,
                               **extra})

        bad = [point(1.5, 0.5), point(0.5, -0.1), point("0.5", 0.5), point(True, 0.5),
               point(0.5, None), json.dumps({"v": 1, "type": "prompt_at", "camera": "wrist",
                                             "x": 0.5, "y": 0.5}),
               json.dumps({"v": 2, "type": "prompt_at", "camera": "front", "x": 0.5,
                           "y": 0.5}), '{"v": 1, "type": "prompt_at", "x": NaN, "y": 0.5}']
        take = json.dumps({"v": 1, "type": "take_control"})

        async def scenario() -> None:
            async with aiohttp.ClientSession() as s:
                async with s.ws_connect(url) as operator, s.ws_connect(url) as watcher:
                    await operator.send_str(take)
                    await asyncio.sleep(0.3)
                    for msg in bad:
                        await operator.send_str(msg)
                    await watcher.send_str(point(float(item[1]), float(item[2])))
                    await asyncio.sleep(0.5)
                    assert app.status()["prompt"] is None, "a watcher set the prompt"
                    await operator.send_str(point(float(item[1]), float(item[2])))
                    await asyncio.sleep(0.5)

        before = app.status()["rejected_messages"]
        run_async(asyncio.wait_for(scenario(), 30.0))
        s = app.status()
        assert s["rejected_messages"] - before == len(bad), s["rejected_messages"]
        assert s["prompt"] is not None and s["prompt"]["name"] == names[int(item[0])], s
    finally:
        app.stop()
