"""`teleop-app`: the data-collection dashboard and headset bridge.

    teleop-app --sim --task pick_cup              # rehearsal on the MuJoCo twin
    teleop-app --sim --host 0.0.0.0 --token-file F   # headset on the LAN (token in F)
    teleop-app --robot zenoh --task pick_cup      # an arm node and camera nodes on the bus
    teleop-app --robot my_arm --cameras realsense --device-option serial=123   # in-process

Parses into AppConfig and runs TeleopApp until Ctrl-C.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from robograsp.bus.options import add_bus_arguments, bus_config_from_args
from robograsp.errors import ConfigError, RoboGraspError
from robograsp.hardware.registry import parse_options
from robograsp.tasks.registry import TASKS
from teleop_app.config import AppConfig
from teleop_app.devices import camera_kinds, robot_kinds
from teleop_app.security import (
    TOKEN_ENV,
    is_loopback,
    new_token,
    read_token_file,
    token_from_env,
)
from teleop_app.server.certs import DEFAULT_CERT_DIR


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="teleop-app", description=__doc__.splitlines()[0])
    p.add_argument("--sim", action="store_true",
                   help="drive the in-process MuJoCo twin (rehearsal; same as --robot sim)")
    p.add_argument("--robot", default=None, choices=robot_kinds(),
                   help="the arm driver (robograsp/hardware/registry.py): sim, the "
                        "in-process twin; zenoh, an arm node on the bus (robograsp "
                        "arm-node); or a registered driver, run in this process")
    p.add_argument("--cameras", default=None, choices=camera_kinds(),
                   help="the camera source: sim, render the arm's scene (the twin, or the "
                        "zenoh arm's mirror); zenoh, camera nodes; realsense; or a "
                        "registered source (default: as --robot where that is a source, "
                        "else sim)")
    p.add_argument("--device-option", action="append", default=[], metavar="KEY=VALUE",
                   help="a setting for the arm driver and camera source (repeatable), "
                        "e.g. --device-option serial=123456")
    p.add_argument("--arm", default=None, help="the arm node's name (default: the spec's)")
    p.add_argument("--pose-from-bus", action="store_true",
                   help="also follow an XR pose stream published on the bus by another app")
    p.add_argument("--task", default="pick_cup", choices=list(TASKS))
    p.add_argument("--target", default=None)
    p.add_argument("--robot-spec", default="rg6", help="built-in robot or robot spec YAML")
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (default loopback)")
    p.add_argument("--port", type=int, default=8080, help="dashboard port")
    p.add_argument("--xr-port", type=int, default=8443, help="headset page / API port")
    p.add_argument("--xr-http", action="store_true",
                   help="serve the headset page over plain HTTP (localhost or adb reverse)")
    token = p.add_mutually_exclusive_group()
    token.add_argument("--token-file", type=Path, default=None,
                       help="read the access token from this file (first line); default: "
                            f"${TOKEN_ENV} if set, else a new token printed in the URLs")
    token.add_argument("--token", default=None,
                       help="access token (visible to every user in the process list: "
                            "prefer --token-file or $" + TOKEN_ENV + ")")
    token.add_argument("--no-token", action="store_true",
                       help="no token on a loopback bind: every local process may then "
                            "control the arm (browser pages still may not)")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="a Host name to answer to beyond localhost and the bound address "
                        "(e.g. this machine's DNS name for a LAN headset); repeatable")
    p.add_argument("--out", type=Path, default=Path("recordings"))
    p.add_argument("--fps", type=float, default=10.0, help="camera/recording rate [Hz]")
    p.add_argument("--control-hz", type=float, default=200.0)
    p.add_argument("--loop-priority", type=int, default=10,
                   help="SCHED_FIFO priority of the control loop where permitted (needs "
                        "CAP_SYS_NICE or an rtprio limit; 0: normal scheduling)")
    p.add_argument("--loop-in-process", action="store_true",
                   help="run the control loop as a thread of the app instead of its own "
                        "process (debugging; the dashboard then shares its GIL)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cert-dir", type=Path, default=DEFAULT_CERT_DIR)
    p.add_argument("--detector", type=Path, default=None,
                   help="grasp-detector weights (.pt): live boxes on the feed, recorded")
    p.add_argument("--jobs-dir", type=Path, default=None,
                   help="folder of background jobs (default: runs/ beside --out)")
    p.add_argument("--max-jobs", type=int, default=1,
                   help="training / eval jobs running at once; the rest queue (default 1)")
    p.add_argument("--data-root", type=Path, action="append", default=[], metavar="DIR",
                   help="a folder jobs may read and write besides --out and --jobs-dir "
                        "(repeatable); any other path in a job is refused")
    add_bus_arguments(p, "hub")
    return p


def config_from_args(args: argparse.Namespace) -> AppConfig:
    kind = args.robot or ("sim" if args.sim else None)
    if kind is None:
        raise RoboGraspError("choose the arm: --sim (the in-process twin) or --robot zenoh "
                             "(an arm node, see `robograsp arm-node --help`)")
    if args.sim and kind != "sim":
        raise RoboGraspError(f"--sim and --robot {kind} contradict each other")
    return AppConfig(sim=kind == "sim", task=args.task, target=args.target,
                     robot=args.robot_spec, host=args.host, port=args.port,
                     xr_port=args.xr_port, xr_http=args.xr_http, token=_token(args),
                     allow_hosts=tuple(args.allow_host),
                     out=args.out, fps=args.fps, control_hz=args.control_hz,
                     loop_priority=args.loop_priority,
                     loop_process=not args.loop_in_process, seed=args.seed,
                     cert_dir=args.cert_dir, detector=args.detector, robot_kind=kind,
                     cameras=args.cameras, bus=bus_config_from_args(args, "hub"),
                     arm=args.arm, pose_from_bus=args.pose_from_bus,
                     jobs_dir=args.jobs_dir, max_jobs=args.max_jobs,
                     data_roots=tuple(args.data_root),
                     device_options=tuple(parse_options(args.device_option).items()))


def _token(args: argparse.Namespace) -> str | None:
    """The token from --token-file, --token or $ROBOGRASP_TOKEN; a new one by default (as
    Jupyter does: other users of this machine must not move the arm); None with --no-token,
    on a loopback bind only."""
    from_env = token_from_env()  # read and removed, so no child process inherits it
    if args.no_token:
        if not is_loopback(args.host):
            raise ConfigError(f"--no-token: only on a loopback --host (got {args.host}); "
                              "off loopback anyone on the network could move the arm")
        return None
    if args.token_file is not None:
        return read_token_file(args.token_file)
    if args.token is not None:
        return args.token
    return from_env if from_env is not None else new_token()


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from teleop_app.app import TeleopApp

    try:
        cfg = config_from_args(args)
        app = TeleopApp(cfg)
        app.start()
    except (RoboGraspError, OSError) as exc:
        print(f"teleop-app: error: {exc}", file=sys.stderr)
        return 2
    urls = app.urls()
    print(f"RoboGrasp teleop (robot {cfg.robot_kind}, cameras {cfg.camera_kind}, "
          f"task {args.task})")
    if cfg.uses_bus:
        bus = cfg.bus_config()
        where = ", ".join([*(f"listen {e}" for e in bus.listen),
                           *(f"connect {e}" for e in bus.connect)]) or str(bus.config_file)
        print(f"  zenoh bus: prefix {bus.prefix}, {where}")
    print(f"  dashboard: {urls['dashboard']}   (viser's own box above names its internal "
          "port, which answers this dashboard's proxy only)")
    print(f"  headset:   {urls['headset']}")
    print(f"  keyboard:  {urls['keyboard']}")
    print(f"  recording to {args.out.resolve()}   (Ctrl-C to quit)", flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stop.wait()
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
