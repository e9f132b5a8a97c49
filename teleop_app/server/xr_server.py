"""The headset endpoint: the WebXR page, its pose WebSocket and the status API.

Served by aiohttp on its own thread and event loop:
    GET /             web/index.html (the WebXR page) and its static files
    GET /keyboard     web/keyboard.html (keyboard teleop for laptop rehearsals)
    GET /ws           WebSocket: XR frames and keys in (xr_messages, keyboard), status out
                      at 5 Hz; each connection is a client of the operator seat (operator.py)
    GET /api/status   JSON status of the app
    /api/jobs ...     background jobs (teleop_app/jobs/api.py), added through `routes`
HTTPS with a self-signed certificate by default (WebXR needs a secure context); plain
HTTP with --xr-http (for localhost or `adb reverse`). Every request first passes
robograsp/http_guard.py (a foreign Host, a foreign Origin, a cross-site request or a
non-JSON action gets 403: docs/security.md); then, when a token is required, every path
but the static assets needs it (401 without; a WebSocket is refused before upgrade). A
page opened with `?token=` gets the token as a cookie and is redirected without it.
"""

from __future__ import annotations

import asyncio
import json
import ssl
from collections.abc import Callable
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

from robograsp.http_guard import HostRule, guard_middleware
from teleop_app.security import AccessPolicy, token_redirect
from teleop_app.server.background import BackgroundServer
from teleop_app.teleop.keyboard import (
    KeyPress,
    PointAt,
    is_command_message,
    parse_key,
    parse_point,
)
from teleop_app.teleop.operator import Client, OperatorSeat
from teleop_app.teleop.xr_input import XRInput
from teleop_app.teleop.xr_messages import MAX_MESSAGE_BYTES, XRMessageError, parse_xr_frame

WEB_DIR = Path(__file__).resolve().parents[2] / "web"
# Static assets (the page's JS and CSS) carry no state and no control, so they are served
# without the token; the page, the WebSocket and the API are not.
PUBLIC_PREFIX = "/static/"

StatusProvider = Callable[[], dict[str, Any]]
KeyHandler = Callable[[KeyPress], None]
PointHandler = Callable[[PointAt], None]
PoseForwarder = Callable[[str | bytes], None]
RouteHook = Callable[[web.Application], None]


class XRServer:
    def __init__(self, host: str, port: int, policy: AccessPolicy, xr: XRInput,
                 status: StatusProvider, ssl_context: ssl.SSLContext | None,
                 on_key: KeyHandler | None = None, web_dir: Path = WEB_DIR,
                 on_pose: PoseForwarder | None = None,
                 routes: tuple[RouteHook, ...] = (), seat: OperatorSeat | None = None,
                 hosts: HostRule | None = None, on_point: PointHandler | None = None) -> None:
        """on_pose: called with each valid pose message from the operator (the zenoh bus);
        routes: hooks that add more API routes (behind the same token check); seat: who
        may control (a private one when not given); hosts: the Host names to answer to
        (default: loopback names and `host`); on_point: the operator's headset pointed
        at its front-camera panel and pulled the trigger (a prompt)."""
        self.hosts = hosts if hosts is not None else HostRule(host)
        self.refused = 0  # requests the browser rules (http_guard) turned away
        self.seat = seat if seat is not None else OperatorSeat()
        self._connections = 0
        self.host, self.port = host, port
        self.policy = policy
        self.xr = xr
        self.status = status
        self.on_key = on_key
        self.on_pose = on_pose
        self.on_point = on_point
        self.routes = routes
        self.ssl_context = ssl_context
        self.web_dir = web_dir
        self.rejected = 0
        self.clients = 0
        self.last_reject_reason = ""
        self._server = BackgroundServer("xr-server", self._app, host, port, ssl_context)

    # --- HTTP ---------------------------------------------------------------------------
    @web.middleware
    async def _auth(self, request: web.Request, handler: Any) -> web.StreamResponse:
        public = request.path.startswith(PUBLIC_PREFIX)
        if not public and not self.policy.allows(request.query, request.headers,
                                                 request.cookies):
            return web.json_response({"error": "missing or wrong token"}, status=401)
        response: web.StreamResponse = await handler(request)
        return response

    def _on_refuse(self, reason: str) -> None:
        self.refused += 1
        self.last_reject_reason = reason

    def _page(self, request: web.Request, name: str) -> web.StreamResponse:
        if "token" in request.query and self.policy.required:
            # Trade the URL's token for the cookie, and drop it from the address bar.
            return token_redirect(request.rel_url, self.policy,
                                  secure=self.ssl_context is not None)
        return web.FileResponse(self.web_dir / name, headers={"Cache-Control": "no-store"})

    async def _index(self, request: web.Request) -> web.StreamResponse:
        return self._page(request, "index.html")

    async def _keyboard(self, request: web.Request) -> web.StreamResponse:
        return self._page(request, "keyboard.html")

    async def _status(self, request: web.Request) -> web.Response:
        return web.json_response(self.status())

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(max_msg_size=MAX_MESSAGE_BYTES * 4, heartbeat=5.0)
        await ws.prepare(request)
        self.clients += 1
        self._connections += 1
        kind = request.query.get("client", "headset")
        kind = kind if kind in ("headset", "keyboard") else "headset"
        client = Client(f"ws-{self._connections}",
                        f"{kind} {self._connections} ({request.remote or '?'})")
        self.seat.connect(client)
        sender = asyncio.ensure_future(self._send_status(ws, client.id))
        try:
            async for msg in ws:
                if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                    try:
                        self._on_message(client.id, msg.data)
                    except XRMessageError as exc:
                        self.rejected += 1
                        self.last_reject_reason = str(exc)
                elif msg.type == WSMsgType.ERROR:  # e.g. a message over max_msg_size
                    self.rejected += 1
                    self.last_reject_reason = f"connection closed: {msg.data}"
                    break
        finally:
            sender.cancel()
            self.clients -= 1
            self.seat.disconnect(client.id)
        return ws

    def _on_message(self, client_id: str, data: str | bytes) -> None:
        """Validate first (rejects are counted whoever sent them), then obey the operator
        only; a watcher's valid input is dropped and counted by the seat."""
        command = is_command_message(data)
        if command is not None and command["type"] == "take_control":
            self.seat.take(client_id)
        elif command is not None and command["type"] == "prompt_at":
            point = parse_point(command)
            if self.on_point is not None and self.seat.allows(client_id):
                self.on_point(point)
        elif command is not None:
            key = parse_key(command)
            if self.on_key is not None and self.seat.allows(client_id):
                self.on_key(key)
        else:
            frame = parse_xr_frame(data)
            if self.seat.allows(client_id):
                self.xr.push(frame, source=client_id)
                if self.on_pose is not None:
                    self.on_pose(data)

    async def _send_status(self, ws: web.WebSocketResponse, client_id: str) -> None:
        while not ws.closed:
            try:
                await ws.send_str(json.dumps({"type": "status", **self.status(),
                                              "control": self.seat.view(client_id)}))
            except (ConnectionError, RuntimeError):
                return
            await asyncio.sleep(0.2)

    def _app(self) -> web.Application:
        app = web.Application(middlewares=[guard_middleware(self.hosts, self._on_refuse),
                                           self._auth],
                              client_max_size=MAX_MESSAGE_BYTES * 4)
        app.router.add_get("/", self._index)
        app.router.add_get("/keyboard", self._keyboard)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/api/status", self._status)
        for add_routes in self.routes:
            add_routes(app)
        app.router.add_static("/static/", self.web_dir, show_index=False)
        return app

    # --- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        self._server.start()

    def stop(self) -> None:
        self._server.stop()

    @property
    def scheme(self) -> str:
        return "https" if self.ssl_context else "http"


def make_ssl_context(cert: Path, key: Path) -> ssl.SSLContext:
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.load_cert_chain(cert, key)
    return ctx
