"""Token rules: loopback is open, anything else needs the token, compared exactly."""

from __future__ import annotations

import pytest

from teleop_app.security import AccessPolicy, is_loopback


@pytest.mark.parametrize("host,expected", [
    ("127.0.0.1", True), ("localhost", True), ("::1", True), ("127.0.0.2", True),
    ("0.0.0.0", False), ("", False), ("192.168.1.20", False), ("::", False), ("myhost", False),
])
def test_is_loopback(host: str, expected: bool) -> None:
    assert is_loopback(host) is expected


def test_loopback_without_token_is_open() -> None:
    policy = AccessPolicy("127.0.0.1", None)
    assert not policy.required and policy.allows({}, {})


def test_lan_bind_generates_a_token_and_requires_it() -> None:
    policy = AccessPolicy("0.0.0.0", None)
    assert policy.required and policy.token and len(policy.token) >= 24
    assert not policy.allows({}, {})
    assert not policy.allows({"token": "wrong"}, {})
    assert not policy.allows({"token": ""}, {})
    assert not policy.allows({}, {"Authorization": "Bearer nope"})
    assert not policy.allows({}, {"Authorization": policy.token})  # scheme required
    assert policy.allows({"token": policy.token}, {})
    assert policy.allows({}, {"Authorization": f"Bearer {policy.token}"})
    assert policy.url_suffix() == f"?token={policy.token}"


def test_given_token_is_required_even_on_loopback() -> None:
    policy = AccessPolicy("127.0.0.1", "a-long-enough-token")
    assert policy.required
    assert not policy.allows({"token": "a-long-enough-tokeN"}, {})
    assert policy.allows({"token": "a-long-enough-token"}, {})
