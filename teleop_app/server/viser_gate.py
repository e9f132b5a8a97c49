"""Viser answers the dashboard proxy and nobody else.

viser has no authentication and no hook on its handshake, and it must listen on a TCP
port: any local process, or a browser page scanning localhost ports, could reach that
port and with it every button of the dashboard. So the dashboard always listens on an
internal loopback port behind DashboardProxy (which checks Host, Origin and the token),
and every handshake on that port (static files and the WebSocket alike) must carry a
secret header that only the proxy adds. The secret is made per process and never leaves
it: it is not in a URL, a file, a log or the environment.

How: viser's server calls `websockets.asyncio.server.serve(handler, ..., process_request=
...)`; `install()` wraps that function so that, for viser's handler only, a check of the
header runs before viser's own `process_request`. A later viser could call the server
another way and skip the wrapper, so `verify()` probes the port after start and the app
refuses to run a dashboard whose port answers without the secret (fail closed).
"""

from __future__ import annotations

import hmac
import http
import inspect
import secrets
import threading
import urllib.error
import urllib.request
from typing import Any

import websockets.asyncio.server as ws_server

HEADER = "X-RoboGrasp-Proxy"
_SECRET = secrets.token_urlsafe(32)
_lock = threading.Lock()
_original: Any = None


class ViserGateError(RuntimeError):
    """viser's port answered a request that did not come through the proxy."""


def proxy_headers() -> dict[str, str]:
    """What the proxy adds to each request it forwards to viser."""
    return {HEADER: _SECRET}


def _is_viser(handler: object) -> bool:
    return str(getattr(handler, "__module__", "")).startswith("viser")


def install() -> None:
    """Wrap the `serve` viser calls (idempotent; other users of websockets pass through)."""
    global _original
    with _lock:
        if _original is not None:
            return
        _original = ws_server.serve

        def serve(handler: Any, *args: Any, process_request: Any = None,
                  **kwargs: Any) -> Any:
            if not _is_viser(handler):
                return _original(handler, *args, process_request=process_request, **kwargs)

            async def gate(connection: Any, request: Any) -> Any:
                given = request.headers.get(HEADER, "")
                if not hmac.compare_digest(given.encode(), _SECRET.encode()):
                    return connection.respond(
                        http.HTTPStatus.FORBIDDEN,
                        "RoboGrasp: the dashboard is served through its proxy only\n")
                if process_request is None:
                    return None
                answer = process_request(connection, request)
                return await answer if inspect.isawaitable(answer) else answer

            return _original(handler, *args, process_request=gate, **kwargs)

        ws_server.serve = serve  # type: ignore[assignment,misc]


def verify(port: int, timeout: float = 5.0) -> None:
    """Probe viser's internal port without the secret: it must answer 403.
    ViserGateError otherwise (the dashboard would be open to any local process)."""
    request = urllib.request.Request(f"http://127.0.0.1:{port}/")
    try:
        with urllib.request.urlopen(request, timeout=timeout) as r:
            status = r.status
    except urllib.error.HTTPError as exc:
        status = exc.code
    if status != http.HTTPStatus.FORBIDDEN:
        raise ViserGateError(
            f"viser's internal port {port} answered {status} to a request without the "
            "proxy's secret; this viser version bypasses teleop_app/server/viser_gate.py, "
            "so the dashboard is not started (it would be open to every local process)")
