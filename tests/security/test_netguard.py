"""The suite's loopback-only rule is enforced (tests/netguard): a connect or a name lookup
beyond loopback, in the test process or in a Python child it starts, is refused and
logged; loopback is untouched."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

LOG = Path(os.environ["ROBOGRASP_NETGUARD_LOG"])


def _take_log(start: int) -> str:
    """What was logged since `start`, then cut back, so this test's own (deliberate)
    attempts do not fail it through the autouse check."""
    with LOG.open("r+", encoding="utf-8") as f:
        f.seek(start)
        text = f.read()
        f.truncate(start)
    return text


def test_a_connect_beyond_loopback_is_refused_in_process_and_in_children() -> None:
    start = LOG.stat().st_size
    # TEST-NET-1 (RFC 5737): routable nowhere, so even a broken guard sends nothing useful.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s, \
            pytest.raises(PermissionError, match="loopback only"):
        s.connect(("192.0.2.1", 9))
    with pytest.raises(PermissionError):
        socket.getaddrinfo("example.invalid", 80)
    child = subprocess.run(
        [sys.executable, "-c", "import socket; s = socket.socket(); s.settimeout(0.2)\n"
         "try: s.connect(('198.51.100.7', 9))\nexcept OSError as e: print(type(e).__name__)"],
        capture_output=True, text=True, timeout=60)
    assert child.stdout.strip() == "PermissionError", child.stdout + child.stderr
    logged = _take_log(start)
    assert "192.0.2.1" in logged and "example.invalid" in logged
    assert "198.51.100.7" in logged  # the child was watched too


def test_loopback_and_unix_sockets_pass() -> None:
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        with socket.create_connection(server.getsockname(), timeout=2):
            pass
    assert socket.getaddrinfo("localhost", 80)
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
        s.close()
