"""Who may talk to a local web server that moves an arm or writes data: the browser rules.

The app's servers (headset page, API, dashboard proxy) and the labelling page listen on
this machine, and the operator's browser also runs pages from other sites. Without these
checks any such page could open their WebSockets, press their buttons or post jobs
(docs/security.md). What is checked, on every request, before any handler runs:

- **Host** (DNS rebinding): the name must be a loopback name, a name given with
  `--allow-host`, or an IP literal this server is bound to. A rebinding page reaches us
  under its own name (`attacker.example`), so its requests fail here; an IP literal
  cannot be rebound.
- **Origin** (cross-site WebSocket and form posts): when a browser says where a request
  comes from, it must be this server's own origin (scheme, host and port), else 403.
  Browsers always send it on WebSocket upgrades and on every non-GET request.
- **Fetch metadata**: Chromium and Firefox say `Sec-Fetch-Site: cross-site` (or
  `same-site`, e.g. another port of localhost) on requests a foreign page caused, even on
  `<img>` or `<script>` loads, which carry no Origin. Only a top-level navigation (the
  operator following a link) may come from elsewhere.
- **Actions** (POST / PUT / PATCH) must be `Content-Type: application/json`: a foreign page
  cannot send that without a CORS preflight, which these servers never grant.

A client that sends no Origin and no fetch metadata is not a browser page but a program on
a machine that can reach the port; the token (teleop_app/security.py) is what stops it.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from urllib.parse import urlsplit

from aiohttp import web

LOOPBACK_NAMES = frozenset({"localhost", "localhost.", "127.0.0.1", "::1"})
BODY_METHODS = frozenset({"POST", "PUT", "PATCH"})
DEFAULT_PORTS = {"http": 80, "https": 443, "ws": 80, "wss": 443}
# Sent on every answer: no framing (a foreign page cannot overlay the dashboard's buttons
# to trick a click), no MIME sniffing, and no Referer that could carry a `?token=` away.
SECURITY_HEADERS = {
    "X-Frame-Options": "DENY",
    "Content-Security-Policy": "frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}

Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]


def split_host(value: str) -> tuple[str, int | None]:
    """`'[::1]:8080'` -> `('::1', 8080)`, `'Example.org'` -> `('example.org', None)`.
    ValueError for anything that is not a host[:port]."""
    value = value.strip().lower()
    if not value or any(c in value for c in "/\\@?# \t"):
        raise ValueError(f"not a host: {value!r}")
    if value.startswith("["):
        end = value.find("]")
        if end < 0:
            raise ValueError(f"not a host: {value!r}")
        name, rest = value[1:end], value[end + 1:]
        ipaddress.IPv6Address(name)  # brackets only around an IPv6 literal
    else:
        name, sep, rest = value.partition(":")
        rest = sep + rest
    if rest and not rest.startswith(":"):
        raise ValueError(f"not a host: {value!r}")
    port = None
    if rest:
        if not rest[1:].isdigit() or not 0 < int(rest[1:]) < 65536:
            raise ValueError(f"bad port in {value!r}")
        port = int(rest[1:])
    if not name:
        raise ValueError(f"not a host: {value!r}")
    return name, port


def _ip(name: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        return ipaddress.ip_address(name)
    except ValueError:
        return None


@dataclass(frozen=True)
class HostRule:
    """Which `Host` names a server answers to. bind: the address it listens on; extra:
    names given with `--allow-host` (e.g. the machine's DNS name, for a LAN headset)."""

    bind: str
    extra: tuple[str, ...] = ()
    _names: frozenset[str] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = set()
        for name in self.extra:
            try:
                names.add(split_host(name)[0])
            except ValueError as exc:
                raise ValueError(f"--allow-host {name!r}: {exc}") from None
        object.__setattr__(self, "_names", frozenset(names))

    @property
    def bind_is_wildcard(self) -> bool:
        return self.bind in ("", "0.0.0.0", "::")

    def allows(self, host_header: str | None) -> bool:
        if not host_header:
            return False
        try:
            name, _ = split_host(host_header)
        except ValueError:
            return False
        if name in LOOPBACK_NAMES or name in self._names:
            return True
        ip = _ip(name)
        if ip is None:
            return False  # a DNS name nobody allowed: a rebinding page, or a typo
        if ip.is_loopback:
            return True
        # A non-loopback literal reaches us only if we listen on it.
        bound = _ip(self.bind)
        return self.bind_is_wildcard or (bound is not None and bound == ip)


def same_origin(origin: str, scheme: str, host_header: str) -> bool:
    """Whether a browser's `Origin` names the server at `scheme://host_header`."""
    if origin == "null":
        return False  # sandboxed frames, file:// pages, data: URLs
    try:
        parts = urlsplit(origin)
        name, port = split_host(parts.netloc)
        host_name, host_port = split_host(host_header)
    except ValueError:
        return False
    if parts.path not in ("", "/") or parts.query or parts.fragment:
        return False
    scheme = {"ws": "http", "wss": "https"}.get(scheme, scheme)
    if parts.scheme != scheme:
        return False
    default = DEFAULT_PORTS.get(scheme)
    return name == host_name and (port or default) == (host_port or default)


def refusal(request: web.Request, rule: HostRule) -> str | None:
    """Why `request` is refused (a sentence for the 403 body), or None when it may pass."""
    host = request.headers.get("Host")
    if not rule.allows(host):
        return (f"Host {host!r} is not this app's (allowed: localhost, 127.0.0.1, [::1], "
                "the address it listens on, names given with --allow-host)")
    origin = request.headers.get("Origin")
    if origin is not None and not same_origin(origin, request.scheme, host or ""):
        return f"Origin {origin!r} is not this app's own origin"
    site = request.headers.get("Sec-Fetch-Site", "").lower()
    if site in ("cross-site", "same-site"):
        navigation = (request.method in ("GET", "HEAD")
                      and request.headers.get("Sec-Fetch-Mode", "").lower() == "navigate"
                      and request.headers.get("Sec-Fetch-Dest", "document").lower()
                      == "document")
        if not navigation:
            return f"a {site} request from another page"
    if request.method in BODY_METHODS and request.content_type != "application/json":
        return (f"{request.method} needs Content-Type: application/json "
                f"(got {request.content_type!r})")
    return None


def guard_middleware(rule: HostRule, on_refuse: Callable[[str], None] | None = None
                     ) -> Callable[[web.Request, Handler], Awaitable[web.StreamResponse]]:
    """An aiohttp middleware that refuses (403, JSON) what `refusal` names, before routing,
    and adds SECURITY_HEADERS to every answer. on_refuse: told each reason (counted)."""

    @web.middleware
    async def guard(request: web.Request, handler: Handler) -> web.StreamResponse:
        reason = refusal(request, rule)
        if reason is not None:
            if on_refuse is not None:
                on_refuse(reason)
            return add_security_headers(web.json_response({"error": reason}, status=403))
        response = await handler(request)
        return add_security_headers(response)

    return guard


def add_security_headers(response: web.StreamResponse) -> web.StreamResponse:
    if not response.prepared:  # a WebSocket or streamed answer has sent its headers
        for key, value in SECURITY_HEADERS.items():
            response.headers.setdefault(key, value)
    return response

