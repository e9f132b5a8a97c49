"""The reverse proxy in front of the Viser dashboard: Host, Origin and token checks.

Viser has no authentication of its own, so in every mode (loopback included) the
dashboard listens on an internal loopback port that answers this proxy only
(server/viser_gate.py), and this proxy is what listens on --host:--port. It refuses what
robograsp/http_guard.py refuses (a foreign Host, a foreign Origin, a cross-site request),
then checks the token when one is required: the first request carries `?token=`, the
proxy sets an HttpOnly, SameSite=Strict cookie and redirects to the same URL without the
token (so it stays out of the history and of any Referer), and the page's assets and its
WebSocket (same origin) are let through by the cookie. Credentials and the Referer are not
forwarded to viser, whose server logs request headers at DEBUG.
"""

from __future__ import annotations

import asyncio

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


class DashboardProxy:
    def __init__(self, host: str, port: int, upstream_port: int, policy: AccessPolicy,
                 hosts: HostRule | None = None) -> None:
        """hosts: the Host names to answer to (default: loopback names and `host`)."""
        self.host, self.port = host, port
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
        client = web.WebSocketResponse(protocols=protocols, max_msg_size=0)
        await client.prepare(request)
        async with self.session.ws_connect(f"ws://{self.upstream}{request.rel_url.path}",
                                            protocols=protocols, max_msg_size=0,
                                            headers=viser_gate.proxy_headers()) as upstream:
            async def pump(src: object, dst: object) -> None:
                async for msg in src:  # type: ignore[attr-defined]
                    if msg.type == WSMsgType.TEXT:
                        await dst.send_str(msg.data)  # type: ignore[attr-defined]
                    elif msg.type == WSMsgType.BINARY:
                        await dst.send_bytes(msg.data)  # type: ignore[attr-defined]
                    else:
                        break
            tasks = [asyncio.ensure_future(pump(client, upstream)),
                     asyncio.ensure_future(pump(upstream, client))]
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in tasks:
                task.cancel()
        await client.close()
        return client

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
