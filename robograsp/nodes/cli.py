"""`robograsp arm-node` and `robograsp camera-node`: bus nodes, each a process of its own.

    robograsp arm-node --sim --task pick_big                 # the twin as an arm node
    robograsp camera-node --sim --task pick_big              # the twin's cameras
    robograsp camera-node --realsense --serial 123456 --depth
    robograsp arm-node --driver my_arm --option address=192.168.1.30   # a registered driver

Drivers and sources are found by name in robograsp/hardware/registry.py (built-ins, entry
points of installed packages, or register_* calls).

Each node connects to the app's default bus endpoint (tcp/127.0.0.1:7447) unless given
--zenoh-* options, and runs until Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from typing import Any, Protocol

from robograsp.bus.options import add_bus_arguments, bus_config_from_args
from robograsp.errors import ConfigError
from robograsp.hardware.registry import (
    DeviceContext,
    arm_driver_names,
    build_arm_driver,
    build_camera_source,
    camera_source_names,
    parse_options,
)
from robograsp.tasks.registry import TASKS


class _Node(Protocol):
    def start(self) -> None: ...

    def stop(self) -> None: ...


def _serve(node: _Node, banner: str) -> int:
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    node.start()
    print(banner, flush=True)
    try:
        stop.wait()
    except KeyboardInterrupt:
        pass
    finally:
        node.stop()
    return 0


def _options(args: argparse.Namespace, names: tuple[str, ...]) -> dict[str, Any]:
    """The node's options: its CLI flags that were given, then `--option key=value`."""
    given = {n: getattr(args, n) for n in names if getattr(args, n, None) is not None}
    return {**given, **parse_options(args.option)}


def _cmd_arm_node(args: argparse.Namespace) -> int:
    from robograsp.bus.session import open_session
    from robograsp.nodes.arm_node import ArmNode, ArmNodeConfig
    from robograsp.sim.robot_spec import load_robot_spec

    name = "sim" if args.sim else args.driver
    if name is None or name not in arm_driver_names(node=True):
        raise ConfigError("arm-node: give --driver NAME (registered: "
                          f"{', '.join(arm_driver_names(node=True))}) or --sim"
                          + (f"; {name!r} is not one" if name is not None else ""))
    bus = bus_config_from_args(args, "node")
    spec = load_robot_spec(args.robot)
    node_cfg = ArmNodeConfig(args.name or spec.name, args.rate, args.command_timeout)
    options = _options(args, ("task", "target", "seed"))
    session = open_session(bus)
    try:
        driver = build_arm_driver(name, DeviceContext(spec, session, bus.keys, options))
        extras = driver.bus_extras(session, bus.keys, node_cfg.arm)
        node = ArmNode(session, bus.keys, driver, node_cfg, after_state=extras)
        return _serve(node, f"arm-node {node_cfg.arm} ({name}"
                            + (f", {options['task']}" if name == "sim" else "")
                            + f") on {bus.keys.arm_state(node_cfg.arm)}")
    finally:
        session.close()


def _cmd_camera_node(args: argparse.Namespace) -> int:
    from robograsp.bus.session import open_session
    from robograsp.nodes.camera_node import CameraNode, CameraNodeConfig

    chosen = [n for n, on in (("sim", args.sim), ("realsense", args.realsense),
                              (args.source, args.source is not None)) if on]
    if len(chosen) != 1 or chosen[0] not in camera_source_names(node=True):
        raise ConfigError("camera-node: give exactly one of --source NAME (registered: "
                          f"{', '.join(camera_source_names(node=True))}), --sim or "
                          "--realsense" + (f"; {chosen[0]!r} is not one" if len(chosen) == 1
                                           else ""))
    name = chosen[0]
    spec = None
    if name == "sim" or args.robot is not None:  # a RealSense needs no robot spec
        from robograsp.sim.robot_spec import load_robot_spec

        spec = load_robot_spec(args.robot or "rg6")
    bus = bus_config_from_args(args, "node")
    node_cfg = CameraNodeConfig(args.fps, args.jpeg_quality)
    options = _options(args, ("task", "target", "seed", "arm", "serial", "name", "width",
                              "height", "fps"))
    if args.depth:
        options.setdefault("depth", True)
    if name == "sim" and "task" not in options:
        raise ConfigError("camera-node --sim: --task is required (the arm node's)")
    session = open_session(bus)
    try:
        source = build_camera_source(name, DeviceContext(spec, session, bus.keys, options))
        node = CameraNode(session, bus.keys, source, node_cfg)
        return _serve(node, f"camera-node {', '.join(source.camera_names)} on "
                            f"{bus.keys.camera_frame_any()}")
    finally:
        session.close()


def add_node_commands(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    a = sub.add_parser("arm-node", help="run an arm node on the zenoh bus (--sim: the twin)")
    a.add_argument("--driver", default=None,
                   help="a registered arm driver (robograsp/hardware/registry.py; built in: sim)")
    a.add_argument("--sim", action="store_true", help="the MuJoCo twin as the arm "
                                                      "(= --driver sim)")
    a.add_argument("--task", default="pick_cup", choices=list(TASKS))
    a.add_argument("--target", default=None)
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--robot", default="rg6", help="built-in robot name or robot spec YAML")
    a.add_argument("--name", default=None, help="arm name on the bus (default: the robot's)")
    a.add_argument("--rate", type=float, default=100.0, help="joint-state rate [Hz]")
    a.add_argument("--command-timeout", type=float, default=0.25,
                   help="hold position after this long without a command [s]")
    a.add_argument("--option", action="append", default=None, metavar="KEY=VALUE",
                   help="a setting for the driver (repeatable), e.g. --option address=...")
    add_bus_arguments(a, "node")
    a.set_defaults(handler=_cmd_arm_node)

    c = sub.add_parser("camera-node", help="run a camera node on the zenoh bus")
    c.add_argument("--source", default=None,
                   help="a registered camera source (robograsp/hardware/registry.py; built in: "
                        "sim, realsense)")
    c.add_argument("--sim", action="store_true", help="the twin's cameras (follows the arm "
                                                      "node; = --source sim)")
    c.add_argument("--realsense", action="store_true", help="a RealSense D4xx (pyrealsense2; "
                                                            "= --source realsense)")
    c.add_argument("--task", default=None, choices=list(TASKS), help="--sim: the arm's task")
    c.add_argument("--target", default=None, help="--sim: the arm node's target")
    c.add_argument("--seed", type=int, default=None, help="--sim: the arm node's seed")
    c.add_argument("--robot", default=None, help="--sim: the arm node's robot (default rg6)")
    c.add_argument("--arm", default=None, help="--sim: the arm node's name")
    c.add_argument("--serial", default=None, help="--realsense: device serial number")
    c.add_argument("--name", default=None, help="--realsense: camera name on the bus "
                                                "(default front)")
    c.add_argument("--depth", action="store_true", help="--realsense: aligned depth too")
    c.add_argument("--width", type=int, default=None, help="[px] (sim 320, RealSense 640)")
    c.add_argument("--height", type=int, default=None, help="[px] (sim 240, RealSense 480)")
    c.add_argument("--fps", type=float, default=30.0)
    c.add_argument("--jpeg-quality", type=int, default=90)
    c.add_argument("--option", action="append", default=None, metavar="KEY=VALUE",
                   help="a setting for the source (repeatable)")
    add_bus_arguments(c, "node")
    c.set_defaults(handler=_cmd_camera_node)


if __name__ == "__main__":  # pragma: no cover - use `robograsp arm-node`
    sys.exit("run `robograsp arm-node` or `robograsp camera-node`")
