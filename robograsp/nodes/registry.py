"""Arm drivers and camera sources by name: the one factory `robograsp arm-node --driver
NAME` and `robograsp camera-node --source NAME` build from.

Built in: the driver `sim` (the twin) and the sources `sim` (the twin's cameras, following
the arm node) and `realsense` (pyrealsense2). A lab adds its own arm or camera without
editing this tree, in either of two ways:

- an installed package declares an entry point in the group `robograsp.arm_drivers` (or
  `robograsp.camera_sources`) whose object is a factory; the entry point's name is the
  `--driver` (or `--source`) name;
- a script calls `register_arm_driver` / `register_camera_source` before running the CLI.

A factory takes a `NodeContext` (the robot spec, the bus session and keys, and the
node's options: the CLI's own flags and any `--option key=value`) and returns the driver
or source. It is called only when its name is asked for, so an SDK that is not installed
costs nothing until then.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from robograsp.errors import ConfigError, unknown_choice

if TYPE_CHECKING:
    import zenoh

    from robograsp.bus.protocol import Keys
    from robograsp.nodes.arm_node import ArmDriver
    from robograsp.nodes.camera_node import CameraSource
    from robograsp.sim.robot_spec import RobotSpec

ARM_GROUP = "robograsp.arm_drivers"
CAMERA_GROUP = "robograsp.camera_sources"


@dataclass(frozen=True)
class NodeContext:
    """What a factory gets. options: the node's settings by name (strings from
    `--option key=value`, typed values from the CLI's own flags); `option` reads one."""

    spec: RobotSpec | None
    session: zenoh.Session
    keys: Keys
    options: Mapping[str, Any] = field(default_factory=dict)

    def option(self, name: str, default: Any = None, *, required: bool = False,
               kind: Callable[[Any], Any] | None = None) -> Any:
        value = self.options.get(name)
        if value is None:
            if required:
                raise ConfigError(f"option {name!r} is required (--{name.replace('_', '-')} "
                                  f"or --option {name}=VALUE)")
            return default
        if kind is not None:
            try:
                return kind(value)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"option {name}={value!r}: {exc}") from exc
        return value


ArmDriverFactory = Callable[[NodeContext], "ArmDriver"]
CameraSourceFactory = Callable[[NodeContext], "CameraSource"]


@dataclass(frozen=True)
class _Entry:
    factory: Callable[[NodeContext], Any]
    help: str


_ARM: dict[str, _Entry] = {}
_CAMERA: dict[str, _Entry] = {}


def register_arm_driver(name: str, factory: ArmDriverFactory, help: str = "") -> None:
    _register(_ARM, "arm driver", name, factory, help)


def register_camera_source(name: str, factory: CameraSourceFactory, help: str = "") -> None:
    _register(_CAMERA, "camera source", name, factory, help)


def _register(table: dict[str, _Entry], kind: str, name: str,
              factory: Callable[[NodeContext], Any], help: str) -> None:
    if not name or not name.replace("-", "").replace("_", "").isalnum():
        raise ConfigError(f"{kind} name {name!r}: use letters, digits, '-' and '_'")
    if name in table and table[name].factory is not factory:
        raise ConfigError(f"{kind} {name!r} is registered already")
    table[name] = _Entry(factory, help)


def _entry_points(group: str) -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=group)}


def arm_driver_names() -> tuple[str, ...]:
    return tuple(sorted({*_ARM, *_entry_points(ARM_GROUP)}))


def camera_source_names() -> tuple[str, ...]:
    return tuple(sorted({*_CAMERA, *_entry_points(CAMERA_GROUP)}))


def _build(table: dict[str, _Entry], group: str, kind: str, name: str,
           ctx: NodeContext) -> Any:
    entry = table.get(name)
    if entry is None:
        ep = _entry_points(group).get(name)
        if ep is None:
            names = sorted({*table, *_entry_points(group)})
            raise ConfigError(unknown_choice(kind, name, tuple(names)))
        try:
            factory = ep.load()
        except Exception as exc:  # noqa: BLE001 - a broken plug-in is named, not a traceback
            raise ConfigError(f"{kind} {name!r} (entry point {ep.value}) failed to load: "
                              f"{exc}") from exc
        entry = _Entry(factory, "")
    return entry.factory(ctx)


def build_arm_driver(name: str, ctx: NodeContext) -> ArmDriver:
    return _build(_ARM, ARM_GROUP, "arm driver", name, ctx)  # type: ignore[no-any-return]


def build_camera_source(name: str, ctx: NodeContext) -> CameraSource:
    return _build(_CAMERA, CAMERA_GROUP, "camera source", name, ctx)  # type: ignore[no-any-return]


# --- built-ins ----------------------------------------------------------------------------
def _sim_driver(ctx: NodeContext) -> ArmDriver:
    from robograsp.nodes.sim_arm import SimArmConfig, SimArmDriver

    if ctx.spec is None:
        raise ConfigError("arm driver 'sim' needs a robot spec")
    return SimArmDriver(ctx.spec, SimArmConfig(
        ctx.option("task", "pick_cup"), ctx.option("target"),
        ctx.option("seed", 0, kind=int)))


def _sim_cameras(ctx: NodeContext) -> CameraSource:
    from robograsp.nodes.sim_arm import SimArmConfig
    from robograsp.nodes.sim_cameras import SimCameraSource
    from robograsp.sim.scene import SceneConfig

    if ctx.spec is None:
        raise ConfigError("camera source 'sim' needs the arm node's robot spec")
    task = ctx.option("task", required=True)
    return SimCameraSource(
        ctx.session, ctx.keys, ctx.spec,
        SimArmConfig(task, ctx.option("target"), ctx.option("seed", 0, kind=int)),
        SceneConfig(image_width=ctx.option("width", 320, kind=int),
                    image_height=ctx.option("height", 240, kind=int)),
        ctx.option("arm"))


def _realsense(ctx: NodeContext) -> CameraSource:
    from robograsp.nodes.realsense import RealSenseCamera, RealSenseConfig

    return RealSenseCamera(RealSenseConfig(
        ctx.option("name", "front"), ctx.option("serial"),
        ctx.option("width", 640, kind=int), ctx.option("height", 480, kind=int),
        int(ctx.option("fps", 30.0, kind=float)),
        ctx.option("depth", False, kind=_flag)))


def _flag(value: Any) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    raise ValueError("expected true or false")


register_arm_driver("sim", _sim_driver, "the MuJoCo twin as the arm")
register_camera_source("sim", _sim_cameras, "the twin's cameras (follows the arm node)")
register_camera_source("realsense", _realsense, "a RealSense D4xx (pyrealsense2)")


def parse_options(pairs: list[str] | None) -> dict[str, str]:
    """`--option key=value` pairs; ConfigError naming a malformed one."""
    out: dict[str, str] = {}
    for pair in pairs or ():
        key, sep, value = pair.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            raise ConfigError(f"--option {pair!r}: expected KEY=VALUE")
        out[key] = value
    return out
