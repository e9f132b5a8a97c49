"""The reverse proxy in front of the Viser dashboard: Host, Origin and token checks.

Viser has no authentication of its own, so in every mode (loopback included) the
dashboard listens on an internal loopback port that answers this proxy only
(server/viser_gate.py), and this proxy is what listens on --host:--port. It refuses what
robograsp/http_guard.py refuses (a foreign Host, a foreign Origin, a cross-site request),
then checks the token when one is required: the first request carries `?token=`, the
proxy sets an HttpOnly, SameSite=Strict cookie and redirects to the same URL without the
token (so it stays out of the history and of any Referer), and the page's assets and its
WebSocket (same origin) are let through by the cookie. Credentials and the Referer are not
forwarded to viser, whose server logs request headers at DEBUG. Each frame a tab sends
on the WebSocket goes to `check` first (dashboard/inputs.py: the values the page's own
widgets can produce); a refused frame is dropped and counted in `rejected`, and a frame
over `MAX_CLIENT_FRAME` closes the connection (viser's page sends small messages; the
scene it receives can be large, so the other direction is unbounded).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

import aiohttp
from aiohttp import WSMsgType, web

from robograsp.http_guard import HostRule, add_security_headers, guard_middleware
from teleop_app.security import AccessPolicy, token_redirect
from teleop_app.server import viser_gate
from teleop_app.server.background import BackgroundServer

HOP_BY_HOP = {"connection", "keep-alive", "transfer-encoding", "upgrade", "content-length",
              "content-encoding", "host"}
# The credentials stop here: viser needs none, and its server logs request headers at DEBUG.
NOT_FORWARDED = HOP_BY_HOP | {"authorization", "cookie", "referer",
                              viser_gate.HEADER.lower()}
MAX_CLIENT_FRAME = 4 * 1024 * 1024  # [bytes] the most a tab may send in one message
FrameCheck = Callable[[bytes], "str | None"]  # why a tab's frame is refused, or None

log = logging.getLogger(__name__)


class DashboardProxy:
    def __init__(self, host: str, port: int, upstream_port: int, policy: AccessPolicy,
                 hosts: HostRule | None = None, check: FrameCheck | None = None) -> None:
        """hosts: the Host names to answer to (default: loopback names and `host`);
        check: asked about each WebSocket frame a tab sends (None: all pass)."""
        self.host, self.port = host, port
        self.check = check
        self.rejected = 0  # frames a tab sent that `check` refused
        self.last_rejected = ""
        self.upstream = f"127.0.0.1:{upstream_port}"
        self.policy = policy
        self.hosts = hosts if hosts is not None else HostRule(host)
        self.refused = 0
        self._session: aiohttp.ClientSession | None = None
        self._server = BackgroundServer("dashboard-proxy", self._app, host, port,
                                        on_startup=self._open_session,
                                        on_cleanup=self._close_session)

    async def _handle(self, request: web.Request) -> web.StreamResponse:
        if not self.policy.allows(request.query, request.headers, request.cookies):
            self.refused += 1
            return web.Response(status=401, text="RoboGrasp dashboard: missing or wrong token")
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return await self._proxy_ws(request)
        if "token" in request.query and request.method == "GET":
            # Trade the URL's token for the cookie, and drop it from the address bar.
            return token_redirect(request.rel_url, self.policy, secure=False)
        url = f"http://{self.upstream}{request.rel_url.path}"
        headers = {k: v for k, v in request.headers.items() if k.lower() not in NOT_FORWARDED}
        headers.update(viser_gate.proxy_headers())
        async with self.session.request(request.method, url, headers=headers,
                                         data=await request.read()) as upstream:
            body = await upstream.read()
            response = web.Response(status=upstream.status, body=body, headers={
                k: v for k, v in upstream.headers.items() if k.lower() not in HOP_BY_HOP})
        return add_security_headers(response)

    @property
    def session(self) -> aiohttp.ClientSession:
        if self._session is None:
            raise RuntimeError("dashboard proxy used before start()")
        return self._session

    async def _proxy_ws(self, request: web.Request) -> web.WebSocketResponse:
        protocols = [p.strip() for p in request.headers.get("Sec-WebSocket-Protocol", "")
                     .split(",") if p.strip()]
        client = web.WebSocketResponse(protocols=protocols, max_msg_size=MAX_CLIENT_FRAME)
        await client.prepare(request)
        async with self.session.ws_connect(f"ws://{self.upstream}{request.rel_url.path}",
                                            protocols=protocols, max_msg_size=0,
                                            headers=viser_gate.proxy_headers()) as upstream:
            async def pump(src: object, dst: object, checked: bool) -> None:
                async for msg in src:  # type: ignore[attr-defined]
                    if msg.type not in (WSMsgType.TEXT, WSMsgType.BINARY):
                        break
                    if checked and not self._allowed(msg):
                        continue
                    if msg.type == WSMsgType.TEXT:
                        await dst.send_str(msg.data)  # type: ignore[attr-defined]
                    else:
                        await dst.send_bytes(msg.data)  # type: ignore[attr-defined]
            tasks = [asyncio.ensure_future(pump(client, upstream, self.check is not None)),
                     asyncio.ensure_future(pump(upstream, client, False))]
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in tasks:
                task.cancel()
        await client.close()
        return client

    def _allowed(self, msg: aiohttp.WSMessage) -> bool:
        assert self.check is not None
        # viser's page sends binary msgpack only; a text frame would end viser's reader.
        try:
            reason = "a text frame" if msg.type == WSMsgType.TEXT else self.check(msg.data)
        except Exception as exc:  # noqa: BLE001 - a check that breaks refuses, not forwards
            reason = f"the check failed ({type(exc).__name__}: {exc})"
        if reason is None:
            return True
        self.rejected += 1
        self.last_rejected = reason
        if self.rejected == 1 or self.rejected % 100 == 0:  # a flood must not flood the log
            log.warning("dashboard: dropped a tab's message (%s; %d so far)", reason,
                        self.rejected)
        return False

    def _app(self) -> web.Application:
        app = web.Application(client_max_size=64 * 1024 * 1024,
                              middlewares=[guard_middleware(self.hosts, self._on_refuse)])
        app.router.add_route("*", "/{tail:.*}", self._handle)
        return app

    def _on_refuse(self, reason: str) -> None:
        self.refused += 1

    async def _open_session(self) -> None:
        self._session = aiohttp.ClientSession()  # bound to the server's loop

    async def _close_session(self) -> None:
        if self._session is not None:
            await self._session.close()

    def start(self) -> None:
        self._server.start()

    def stop(self) -> None:
        self._server.stop()
