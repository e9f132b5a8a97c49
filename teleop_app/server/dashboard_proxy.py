"""A token-checking reverse proxy in front of the Viser dashboard.

Viser has no authentication of its own, so when a token is required the dashboard server
listens on an internal loopback port and this proxy is what listens on --host:--port. The
first request must carry `?token=`; the proxy then sets an HttpOnly, SameSite=Strict
cookie so the page's assets and its WebSocket (same origin) are let through too.
"""

from __future__ import annotations

import asyncio

import aiohttp
from aiohttp import WSMsgType, web

from teleop_app.security import COOKIE, AccessPolicy
from teleop_app.server.background import BackgroundServer

HOP_BY_HOP = {"connection", "keep-alive", "transfer-encoding", "upgrade", "content-length",
              "content-encoding", "host"}
# The credentials stop here: viser needs none, and its server logs request headers at DEBUG.
NOT_FORWARDED = HOP_BY_HOP | {"authorization", "cookie"}


class DashboardProxy:
    def __init__(self, host: str, port: int, upstream_port: int, policy: AccessPolicy) -> None:
        self.host, self.port = host, port
        self.upstream = f"127.0.0.1:{upstream_port}"
        self.policy = policy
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
        url = f"http://{self.upstream}{request.rel_url.path}"
        headers = {k: v for k, v in request.headers.items() if k.lower() not in NOT_FORWARDED}
        async with self.session.request(request.method, url, headers=headers,
                                         data=await request.read()) as upstream:
            body = await upstream.read()
            response = web.Response(status=upstream.status, body=body, headers={
                k: v for k, v in upstream.headers.items() if k.lower() not in HOP_BY_HOP})
        if "token" in request.query:
            response.set_cookie(COOKIE, request.query["token"], httponly=True,
                                samesite="Strict")
        return response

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
                                            protocols=protocols, max_msg_size=0) as upstream:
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
        app = web.Application(client_max_size=64 * 1024 * 1024)
        app.router.add_route("*", "/{tail:.*}", self._handle)
        return app

    async def _open_session(self) -> None:
        self._session = aiohttp.ClientSession()  # bound to the server's loop

    async def _close_session(self) -> None:
        if self._session is not None:
            await self._session.close()

    def start(self) -> None:
        self._server.start()

    def stop(self) -> None:
        self._server.stop()
