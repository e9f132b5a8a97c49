"""The suite's network rule, enforced: no test sends a packet beyond this machine.

Tests, benchmarks and soaks may reach loopback (127.0.0.0/8, ::1) and Unix sockets only.
An audit hook (PEP 578) sees every Python socket `connect`, `sendto` and name lookup; one
to any other address is refused with PermissionError (so nothing is sent) and written to
the file named by $ROBOGRASP_NETGUARD_LOG, which tests/conftest.py reads after each test
and fails it. tests/conftest.py installs the hook in the test process and puts this folder
on PYTHONPATH, so every Python child a test starts (the app, nodes, jobs, the loop and
writer processes) imports this file as its `sitecustomize` and is watched the same way.
Native sockets (zenoh's Rust core, Chromium) are outside the hook: the tests give them
loopback endpoints only, and zenoh's multicast scouting is off in every BusConfig.
"""

from __future__ import annotations

import ipaddress
import os
import socket
import sys

LOG_ENV = "ROBOGRASP_NETGUARD_LOG"
_LOCAL_NAMES = {"localhost", "localhost.", "", None}


def _allowed_host(host: object) -> bool:
    if isinstance(host, bytes):
        host = host.decode(errors="replace")
    if host in _LOCAL_NAMES:
        return True
    if not isinstance(host, str):
        return False
    try:
        address = ipaddress.ip_address(host.split("%")[0])
    except ValueError:
        return False  # a name: resolving it would already ask a DNS server
    if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
        address = address.ipv4_mapped
    return address.is_loopback or address.is_unspecified


def _violation(what: str) -> None:
    path = os.environ.get(LOG_ENV)
    if path:
        with open(path, "a", encoding="utf-8") as f:
            f.write(f"pid {os.getpid()} ({' '.join(sys.argv)[:120]}): {what}\n")
    raise PermissionError(f"tests may reach loopback only; refused: {what}")


def _hook(event: str, args: tuple[object, ...]) -> None:
    if event in ("socket.connect", "socket.sendto"):
        sock, address = args[0], args[1]
        family = getattr(sock, "family", None)
        if family in (socket.AF_INET, socket.AF_INET6) and isinstance(address, tuple) \
                and not _allowed_host(address[0]):
            _violation(f"{event} to {address!r}")
    elif event == "socket.getaddrinfo":
        if not _allowed_host(args[0]):
            _violation(f"name lookup of {args[0]!r}")
    elif event == "socket.gethostbyname":
        if not _allowed_host(args[0]):
            _violation(f"name lookup of {args[0]!r}")


def install() -> None:
    if not getattr(sys, "_robograsp_netguard", False):
        sys.addaudithook(_hook)
        sys._robograsp_netguard = True  # type: ignore[attr-defined]


if os.environ.get(LOG_ENV):
    install()
