"""An aiohttp application served on its own thread and event loop.

The app's servers (headset endpoint, dashboard proxy) live beside threads that are not
asyncio (control loop, physics, cameras); each gets a private loop on a daemon thread.
"""

from __future__ import annotations

import asyncio
import ssl
import threading
from collections.abc import Awaitable, Callable

from aiohttp import web

Hook = Callable[[], Awaitable[None]]


class BackgroundServer:
    """`start()` returns once the socket listens (or raises its error); `stop()` joins.

    on_startup / on_cleanup: coroutines run on the server's loop before it listens and
    after it stops (e.g. to open and close a client session bound to that loop).
    """

    def __init__(self, name: str, make_app: Callable[[], web.Application], host: str,
                 port: int, ssl_context: ssl.SSLContext | None = None,
                 on_startup: Hook | None = None, on_cleanup: Hook | None = None) -> None:
        self.name = name
        self._make_app = make_app
        self.host, self.port = host, port
        self.ssl_context = ssl_context
        self._on_startup, self._on_cleanup = on_startup, on_cleanup
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._serve, name=self.name, daemon=True)
        self._thread.start()
        self._ready.wait(timeout=10.0)
        if self._error is not None:
            raise self._error

    def _serve(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        asyncio.set_event_loop(loop)
        runner = web.AppRunner(self._make_app(), access_log=None)
        try:
            if self._on_startup is not None:
                loop.run_until_complete(self._on_startup())
            loop.run_until_complete(runner.setup())
            site = web.TCPSite(runner, self.host, self.port, ssl_context=self.ssl_context)
            loop.run_until_complete(site.start())
        except BaseException as exc:  # noqa: BLE001 - reported to start()
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        loop.run_forever()
        if self._on_cleanup is not None:
            loop.run_until_complete(self._on_cleanup())
        loop.run_until_complete(runner.cleanup())
        loop.close()

    def stop(self) -> None:
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._loop.stop)
        if self._thread is not None:
            self._thread.join(timeout=5.0)
