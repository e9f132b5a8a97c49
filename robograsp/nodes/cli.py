"""`robograsp arm-node` and `robograsp camera-node`: bus nodes, each a process of its own.

    robograsp arm-node --sim --task pick_big                 # the twin as an arm node
    robograsp camera-node --sim --task pick_big              # the twin's cameras
    robograsp camera-node --realsense --serial 123456 --depth

Each node connects to the app's default bus endpoint (tcp/127.0.0.1:7447) unless given
--zenoh-* options, and runs until Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from typing import Protocol

from robograsp.bus.options import add_bus_arguments, bus_config_from_args
from robograsp.errors import ConfigError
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


def _cmd_arm_node(args: argparse.Namespace) -> int:
    if not args.sim:
        raise ConfigError("arm-node: only --sim is built in; a real arm needs a driver "
                          "(docs/protocol.md, 'Writing a driver for your arm')")
    from robograsp.bus.session import open_session
    from robograsp.nodes.arm_node import ArmNode, ArmNodeConfig
    from robograsp.nodes.sim_arm import SimArmConfig, SimArmDriver, WorldPublisher
    from robograsp.sim.robot_spec import load_robot_spec

    bus = bus_config_from_args(args, "node")
    spec = load_robot_spec(args.robot)
    node_cfg = ArmNodeConfig(args.name or spec.name, args.rate, args.command_timeout)
    driver = SimArmDriver(spec, SimArmConfig(args.task, args.target, args.seed))
    session = open_session(bus)
    try:
        world = WorldPublisher(session, bus.keys, node_cfg.arm, driver)
        node = ArmNode(session, bus.keys, driver, node_cfg, after_state=world)
        return _serve(node, f"arm-node {node_cfg.arm} (sim, {args.task}) on "
                            f"{bus.keys.arm_state(node_cfg.arm)}")
    finally:
        session.close()


def _cmd_camera_node(args: argparse.Namespace) -> int:
    from robograsp.bus.session import open_session
    from robograsp.nodes.camera_node import CameraNode, CameraNodeConfig, CameraSource

    if args.sim == args.realsense:
        raise ConfigError("camera-node: give exactly one of --sim or --realsense")
    bus = bus_config_from_args(args, "node")
    node_cfg = CameraNodeConfig(args.fps, args.jpeg_quality)
    session = open_session(bus)
    try:
        source: CameraSource
        if args.sim:
            from robograsp.nodes.sim_arm import SimArmConfig
            from robograsp.nodes.sim_cameras import SimCameraSource
            from robograsp.sim.robot_spec import load_robot_spec
            from robograsp.sim.scene import SceneConfig

            if args.task is None:
                raise ConfigError("camera-node --sim: --task is required (the arm node's)")
            spec = load_robot_spec(args.robot)
            source = SimCameraSource(
                session, bus.keys, spec, SimArmConfig(args.task, args.target, args.seed),
                SceneConfig(image_width=args.width or 320, image_height=args.height or 240),
                args.arm)
        else:
            from robograsp.nodes.realsense import RealSenseCamera, RealSenseConfig

            source = RealSenseCamera(RealSenseConfig(
                args.name, args.serial, args.width or 640, args.height or 480,
                int(args.fps), args.depth))
        node = CameraNode(session, bus.keys, source, node_cfg)
        return _serve(node, f"camera-node {', '.join(source.camera_names)} on "
                            f"{bus.keys.camera_frame_any()}")
    finally:
        session.close()


def add_node_commands(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    a = sub.add_parser("arm-node", help="run an arm node on the zenoh bus (--sim: the twin)")
    a.add_argument("--sim", action="store_true", help="the MuJoCo twin as the arm")
    a.add_argument("--task", default="pick_cup", choices=list(TASKS))
    a.add_argument("--target", default=None)
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--robot", default="rg6", help="built-in robot name or robot spec YAML")
    a.add_argument("--name", default=None, help="arm name on the bus (default: the robot's)")
    a.add_argument("--rate", type=float, default=100.0, help="joint-state rate [Hz]")
    a.add_argument("--command-timeout", type=float, default=0.25,
                   help="hold position after this long without a command [s]")
    add_bus_arguments(a, "node")
    a.set_defaults(handler=_cmd_arm_node)

    c = sub.add_parser("camera-node", help="run a camera node on the zenoh bus")
    c.add_argument("--sim", action="store_true", help="the twin's cameras (follows the arm node)")
    c.add_argument("--realsense", action="store_true", help="a RealSense D4xx (pyrealsense2)")
    c.add_argument("--task", default=None, choices=list(TASKS), help="--sim: the arm's task")
    c.add_argument("--target", default=None, help="--sim: the arm node's target")
    c.add_argument("--seed", type=int, default=0, help="--sim: the arm node's seed")
    c.add_argument("--robot", default="rg6", help="--sim: the arm node's robot")
    c.add_argument("--arm", default=None, help="--sim: the arm node's name")
    c.add_argument("--serial", default=None, help="--realsense: device serial number")
    c.add_argument("--name", default="front", help="--realsense: camera name on the bus")
    c.add_argument("--depth", action="store_true", help="--realsense: aligned depth too")
    c.add_argument("--width", type=int, default=None, help="[px] (sim 320, RealSense 640)")
    c.add_argument("--height", type=int, default=None, help="[px] (sim 240, RealSense 480)")
    c.add_argument("--fps", type=float, default=30.0)
    c.add_argument("--jpeg-quality", type=int, default=90)
    add_bus_arguments(c, "node")
    c.set_defaults(handler=_cmd_camera_node)


if __name__ == "__main__":  # pragma: no cover - use `robograsp arm-node`
    sys.exit("run `robograsp arm-node` or `robograsp camera-node`")
