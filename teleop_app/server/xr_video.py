"""The cameras in the headset: `/video`, a WebSocket of JPEG frames beside the pose stream.

Each new camera snapshot is annotated once (the front view carries the live detector's
boxes and the prompt box, as on the dashboard: perception/overlay.py), JPEG-encoded off
the event loop, and offered to every headset. A headset gets the newest frame set only
after it has acknowledged drawing the previous one: at most one frame set is in flight per
headset, so a slow headset skips stale frames instead of queuing them, and the pose
WebSocket (`/ws`, a connection of its own) never waits behind video.

Message (binary): 4-byte big-endian header length, a JSON header
`{"id", "cameras": [[name, nbytes, width, height], ...]}`, then the JPEGs in that order.
The page answers `{"type": "drawn", "id": N}` once the frames are on its textures.

Measured per headset from those answers (`status()`, merged into /api/status):
`xr_video_fps` is the lowest drawn-frame rate over the connected headsets, and
`xr_video_age_ms_p50` the median time from a frame reaching the app (rendered, or decoded
from the bus) to the headset's answer that it is drawn, so it includes the answer's trip
back: an upper bound on capture-to-display inside the app.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from aiohttp import WSMsgType, web

from robograsp.sim.observe import Observation
from teleop_app.timing import RateMeter

JPEG_QUALITY = 75
MAX_FPS = 30.0  # never more frame sets a second to one headset
AGE_WINDOW = 200  # answers kept for the median age
Annotate = Callable[[Observation], dict[str, np.ndarray]]


@dataclass
class _FrameSet:
    id: int
    arrived: float  # time.monotonic() when the snapshot reached the app
    payload: bytes


class XRVideo:
    def __init__(self, annotate: Annotate, quality: int = JPEG_QUALITY,
                 max_fps: float = MAX_FPS) -> None:
        """annotate: the images to show for a snapshot, by camera (front with overlays)."""
        self.annotate = annotate
        self.quality = quality
        self.period = 1.0 / max_fps
        self._snapshot: tuple[Observation, float] | None = None
        self._encoded: _FrameSet | None = None
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._rates: dict[int, RateMeter] = {}
        self._ages: deque[float] = deque(maxlen=AGE_WINDOW)
        self._clients = itertools.count(1)

    # --- camera side (the rig's thread) -------------------------------------------------
    def on_snapshot(self, snapshot: Observation) -> None:
        self._snapshot = (snapshot, time.monotonic())

    def _encode(self, snapshot: Observation, arrived: float) -> _FrameSet:
        images = self.annotate(snapshot)
        header: list[list[Any]] = []
        blobs: list[bytes] = []
        for name, image in images.items():
            ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                                    [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            if not ok:
                continue
            blob = jpeg.tobytes()
            header.append([name, len(blob), int(image.shape[1]), int(image.shape[0])])
            blobs.append(blob)
        frame_id = next(self._ids)
        head = json.dumps({"id": frame_id, "cameras": header}).encode()
        return _FrameSet(frame_id, arrived, struct.pack(">I", len(head)) + head + b"".join(blobs))

    async def _newest(self) -> _FrameSet | None:
        """The newest snapshot's frame set, encoded once for every headset."""
        current = self._snapshot
        if current is None:
            return None
        cached = self._encoded
        if cached is not None and cached.arrived == current[1]:
            return cached
        loop = asyncio.get_running_loop()
        encoded = await loop.run_in_executor(None, self._encode, *current)
        self._encoded = encoded
        return encoded

    # --- the WebSocket ------------------------------------------------------------------
    def register(self, app: web.Application) -> None:
        app.router.add_get("/video", self._ws)

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(max_msg_size=4096, heartbeat=5.0)
        await ws.prepare(request)
        client = next(self._clients)
        meter = RateMeter(window=2.0)
        with self._lock:
            self._rates[client] = meter
        drawn = asyncio.Event()
        drawn.set()
        sent: dict[int, float] = {}  # frame id -> when it reached the app

        async def send() -> None:
            last, next_slot = 0, 0.0
            while not ws.closed:
                try:
                    await asyncio.wait_for(drawn.wait(), timeout=2.0)
                except asyncio.TimeoutError:
                    pass  # an answer lost (or a page busy): offer the newest again
                wait = next_slot - time.monotonic()
                if wait > 0:  # at most max_fps frame sets a second
                    await asyncio.sleep(wait)
                frame = await self._newest()
                if frame is None or frame.id == last:
                    await asyncio.sleep(0.005)  # the cameras' next snapshot
                    continue
                drawn.clear()
                sent.clear()
                sent[frame.id] = frame.arrived
                last, next_slot = frame.id, time.monotonic() + self.period
                try:
                    await ws.send_bytes(frame.payload)
                except (ConnectionError, RuntimeError):
                    return

        sender = asyncio.ensure_future(send())
        try:
            async for msg in ws:
                if msg.type != WSMsgType.TEXT:
                    break  # the page sends only answers: anything else ends the stream
                try:
                    answer = json.loads(msg.data)
                    frame_id = int(answer["id"])
                except (ValueError, KeyError, TypeError, OverflowError):  # {"id": 1e400}
                    break
                arrived = sent.pop(frame_id, None)
                if arrived is None:
                    continue  # not the frame in flight: ignored
                now = time.monotonic()
                meter.tick(now)
                with self._lock:
                    self._ages.append((now - arrived) * 1000.0)
                drawn.set()
        finally:
            sender.cancel()
            with self._lock:
                self._rates.pop(client, None)
        return ws

    # --- status -------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        with self._lock:
            rates = [m.rate() for m in self._rates.values()]
            ages = list(self._ages)
        return {
            "xr_video_clients": len(rates),
            "xr_video_fps": round(min(rates), 1) if rates else None,
            "xr_video_age_ms_p50": round(float(np.median(ages)), 1) if ages and rates
            else None,
        }
