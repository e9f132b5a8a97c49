"""The --zenoh-* command-line options, shared by `teleop-app` and the `robograsp` nodes."""

from __future__ import annotations

import argparse
from pathlib import Path

from robograsp.bus.protocol import DEFAULT_PREFIX
from robograsp.bus.session import DEFAULT_HUB, BusConfig


def add_bus_arguments(p: argparse.ArgumentParser, role: str) -> None:
    """role: "hub" (the app: listens on the default endpoint) or "node" (connects to it)."""
    default = f"listen on {DEFAULT_HUB}" if role == "hub" else f"connect to {DEFAULT_HUB}"
    g = p.add_argument_group("zenoh bus", f"default: peer mode, {default}, no scouting")
    g.add_argument("--zenoh-prefix", default=DEFAULT_PREFIX,
                   help="key prefix (separates rigs sharing a network)")
    g.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                   help="listen on ENDPOINT, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                   help="connect to ENDPOINT, e.g. tcp/192.168.1.20:7447 (repeatable)")
    g.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE",
                   help="zenoh JSON5 config (TLS, auth, routers); --zenoh-listen/--connect "
                        "override its endpoints")


def bus_config_from_args(args: argparse.Namespace, role: str) -> BusConfig:
    make = BusConfig.hub if role == "hub" else BusConfig.node
    return make(args.zenoh_prefix, tuple(args.zenoh_listen), tuple(args.zenoh_connect),
                args.zenoh_config)
