"""Access control: loopback binds are open, anything else needs a token.

The app moves a physical arm, so nobody on the LAN may move it by opening a URL. A token
is generated when the app binds beyond loopback (or given with --token); it travels as a
`?token=` query parameter or an `Authorization: Bearer` header and is compared in
constant time.
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
from collections.abc import Mapping

TOKEN_BYTES = 24
COOKIE = "robograsp_token"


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
