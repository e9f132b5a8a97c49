"""Access control: who holds the token may see and move the arm.

The app moves a physical arm, so nobody on the LAN, and no other user of this machine,
may move it by opening a URL. `teleop-app` makes a token at every start unless one is given
(`--token-file`, `ROBOGRASP_TOKEN`, or `--token`, which the process list shows); only
`--no-token` on a loopback bind opens the app to every local process. The token travels as
a `?token=` query parameter (traded for a cookie on the first page load), the cookie, or an
`Authorization: Bearer` header, and is compared in constant time. What a browser page may
do whatever the token is decided by robograsp/http_guard.py (Host, Origin, fetch metadata).
"""

from __future__ import annotations

import hmac
import ipaddress
import os
import secrets
from collections.abc import Mapping
from pathlib import Path

from aiohttp import web
from yarl import URL

from robograsp.errors import ConfigError

TOKEN_BYTES = 24
MIN_TOKEN_CHARS = 16
COOKIE = "robograsp_token"
TOKEN_ENV = "ROBOGRASP_TOKEN"


def is_loopback(host: str) -> bool:
    """Whether binding `host` exposes the app to this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    return secrets.token_urlsafe(TOKEN_BYTES)


def check_token(token: str, source: str) -> str:
    """A token as given by the user: long enough, printable, no spaces (it goes in URLs)."""
    token = token.strip()
    if len(token) < MIN_TOKEN_CHARS:
        raise ConfigError(f"{source}: the token must have at least {MIN_TOKEN_CHARS} "
                          f"characters, got {len(token)}")
    if not all(c.isascii() and c.isprintable() and not c.isspace() for c in token):
        raise ConfigError(f"{source}: the token must be printable ASCII without spaces")
    return token


def read_token_file(path: Path) -> str:
    """The token in `path` (first line); the file should be readable by its owner only."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"--token-file {path}: cannot read it ({exc})") from None
    lines = text.splitlines()
    return check_token(lines[0] if lines else "", f"--token-file {path}")


def token_from_env() -> str | None:
    """ROBOGRASP_TOKEN, removed from the environment once read, so the app's child
    processes (jobs, the control loop, the writer) never inherit it."""
    value = os.environ.pop(TOKEN_ENV, None)
    return None if value is None else check_token(value, TOKEN_ENV)


def without_token(url: URL) -> str:
    """`url` (path and query) with its `token` parameter removed."""
    return str(url.with_query([(k, v) for k, v in url.query.items() if k != "token"]))


def token_redirect(url: URL, policy: "AccessPolicy", secure: bool) -> web.Response:
    """A page opened with `?token=`: set the cookie that stands for the token and send the
    browser to the same URL without it, so the token stays out of the history, the address
    bar and any Referer. The cookie is not readable from scripts (HttpOnly), never sent with
    a request another site caused (SameSite=Strict) and, over HTTPS, never sent in clear."""
    response = web.Response(status=303, headers={"Location": without_token(url),
                                                 "Cache-Control": "no-store"})
    if policy.token is not None:
        response.set_cookie(COOKIE, policy.token, httponly=True, samesite="Strict",
                            secure=secure, path="/")
    return response


class AccessPolicy:
    """Decides whether a request may see or control the app.

    token None means open access, which is only allowed on a loopback bind.
    """

    def __init__(self, host: str, token: str | None) -> None:
        if token is None and not is_loopback(host):
            token = new_token()
        self.host = host
        self._token = token

    @property
    def required(self) -> bool:
        return self._token is not None

    @property
    def token(self) -> str | None:
        """The token, for the start-up banner only; never log it elsewhere."""
        return self._token

    def allows(self, query: Mapping[str, str], headers: Mapping[str, str],
               cookies: Mapping[str, str] | None = None) -> bool:
        """True when no token is required or the request carries the right one (query
        parameter, bearer header, or the cookie the dashboard proxy sets)."""
        if self._token is None:
            return True
        given = query.get("token")
        if given is None and cookies is not None:
            given = cookies.get(COOKIE)
        if given is None:
            auth = headers.get("Authorization", "")
            if auth.startswith("Bearer "):
                given = auth[len("Bearer "):]
        if not given:
            return False
        return hmac.compare_digest(given.encode(), self._token.encode())

    def url_suffix(self) -> str:
        return f"?token={self._token}" if self._token else ""
