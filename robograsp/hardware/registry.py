"""Arms and cameras by name: the one factory that `teleop-app --robot NAME --cameras NAME`,
`robograsp arm-node --driver NAME` and `robograsp camera-node --source NAME` build from.

Built in: the arm drivers `sim` (the twin) and `zenoh` (an arm node on the bus, for the
app), and the camera sources `sim` (the twin's cameras), `realsense` (pyrealsense2) and
`zenoh` (camera nodes on the bus, for the app). Every driver or source runs in the app's
process or, except the `zenoh` ones (`remote`: they are the app's end of the bus), as a bus
node. A lab adds its own arm or camera without editing this tree, in either of two ways:

- an installed package declares an entry point in the group `robograsp.arm_drivers` (or
  `robograsp.camera_sources`) whose object is a factory; the entry point's name is the
  `--driver` / `--robot` (or `--source` / `--cameras`) name;
- a script calls `register_arm_driver` / `register_camera_source` before running the CLI.

A factory takes a `DeviceContext` (the robot spec, the bus session and keys when one is
open, the scene to follow in the app, and the options: the CLI's own flags and any
`--option key=value`) and returns the driver or source. It is called only when its name is
asked for, so an SDK that is not installed costs nothing until then.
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
    from robograsp.hardware.arm import ArmDriver, TwinHolder
    from robograsp.hardware.camera import CameraSource
    from robograsp.hardware.sim_arm import SimArmConfig
    from robograsp.sim.robot_spec import RobotSpec
    from robograsp.sim.scene import SceneConfig

ARM_GROUP = "robograsp.arm_drivers"
CAMERA_GROUP = "robograsp.camera_sources"


@dataclass(frozen=True)
class DeviceContext:
    """What a factory gets. options: the device's settings by name (strings from
    `--option key=value`, typed values from the CLI's own flags; `option` reads one);
    session/keys: the bus, None where none is open; follow: in the app, the arm's scene
    (its twin or mirror) for a camera source that renders or names it."""

    spec: RobotSpec | None
    session: zenoh.Session | None
    keys: Keys | None
    options: Mapping[str, Any] = field(default_factory=dict)
    follow: TwinHolder | None = None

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

    def require_bus(self, what: str) -> tuple[zenoh.Session, Keys]:
        if self.session is None or self.keys is None:
            raise ConfigError(f"{what} needs the zenoh bus, which is not open")
        return self.session, self.keys


ArmDriverFactory = Callable[[DeviceContext], "ArmDriver"]
CameraSourceFactory = Callable[[DeviceContext], "CameraSource"]


@dataclass(frozen=True)
class _Entry:
    factory: Callable[[DeviceContext], Any]
    help: str
    needs_bus: bool = False  # the app opens its zenoh session for it
    remote: bool = False  # the app's end of the bus: never run as a node itself


_ARM: dict[str, _Entry] = {}
_CAMERA: dict[str, _Entry] = {}


def register_arm_driver(name: str, factory: ArmDriverFactory, help: str = "", *,
                        needs_bus: bool = False, remote: bool = False) -> None:
    _register(_ARM, "arm driver", name, _Entry(factory, help, needs_bus, remote))


def register_camera_source(name: str, factory: CameraSourceFactory, help: str = "", *,
                           needs_bus: bool = False, remote: bool = False) -> None:
    _register(_CAMERA, "camera source", name, _Entry(factory, help, needs_bus, remote))


def _register(table: dict[str, _Entry], kind: str, name: str, entry: _Entry) -> None:
    if not name or not name.replace("-", "").replace("_", "").isalnum():
        raise ConfigError(f"{kind} name {name!r}: use letters, digits, '-' and '_'")
    if name in table and table[name].factory is not entry.factory:
        raise ConfigError(f"{kind} {name!r} is registered already")
    table[name] = entry


def _entry_points(group: str) -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=group)}


def _names(table: dict[str, _Entry], group: str, node: bool) -> tuple[str, ...]:
    # Plug-ins (entry points) run anywhere; only built-in entries can be `remote`.
    own = {n for n, e in table.items() if not (node and e.remote)}
    return tuple(sorted({*own, *_entry_points(group)}))


def arm_driver_names(node: bool = False) -> tuple[str, ...]:
    """Every registered arm driver; node=True: those an arm node can run."""
    return _names(_ARM, ARM_GROUP, node)


def camera_source_names(node: bool = False) -> tuple[str, ...]:
    """Every registered camera source; node=True: those a camera node can run."""
    return _names(_CAMERA, CAMERA_GROUP, node)


def arm_needs_bus(name: str) -> bool:
    entry = _ARM.get(name)
    return entry is not None and entry.needs_bus


def camera_needs_bus(name: str) -> bool:
    entry = _CAMERA.get(name)
    return entry is not None and entry.needs_bus


def _build(table: dict[str, _Entry], group: str, kind: str, name: str,
           ctx: DeviceContext) -> Any:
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


def build_arm_driver(name: str, ctx: DeviceContext) -> ArmDriver:
    return _build(_ARM, ARM_GROUP, "arm driver", name, ctx)  # type: ignore[no-any-return]


def build_camera_source(name: str, ctx: DeviceContext) -> CameraSource:
    return _build(_CAMERA, CAMERA_GROUP, "camera source", name, ctx)  # type: ignore[no-any-return]


# --- built-ins ----------------------------------------------------------------------------
def _scene(ctx: DeviceContext, width: int, height: int) -> SceneConfig:
    from robograsp.sim.scene import SceneConfig

    return SceneConfig(image_width=ctx.option("width", width, kind=int),
                       image_height=ctx.option("height", height, kind=int))


def _scene_args(ctx: DeviceContext, what: str, **extra: Any) -> SimArmConfig:
    from robograsp.hardware.sim_arm import SimArmConfig

    if ctx.spec is None:
        raise ConfigError(f"{what} needs a robot spec")
    return SimArmConfig(ctx.option("task", "pick_cup"), ctx.option("target"),
                        ctx.option("seed", 0, kind=int), **extra)


def _sim_driver(ctx: DeviceContext) -> ArmDriver:
    from robograsp.hardware.sim_arm import SimArmDriver

    cfg = _scene_args(ctx, "arm driver 'sim'", chunk=ctx.option("chunk", 0.002, kind=float))
    return SimArmDriver(ctx.spec, cfg, _scene(ctx, 320, 240))  # type: ignore[arg-type]


def _remote_arm(ctx: DeviceContext) -> ArmDriver:
    from robograsp.nodes.remote_arm import RemoteArm

    session, keys = ctx.require_bus("arm driver 'zenoh'")
    return RemoteArm(ctx.spec, session, keys,  # type: ignore[arg-type]
                     _scene_args(ctx, "arm driver 'zenoh'"), _scene(ctx, 320, 240),
                     ctx.option("arm"))


def _sim_cameras(ctx: DeviceContext) -> CameraSource:
    from robograsp.hardware.sim_cameras import SimCameraSource

    if ctx.follow is not None:  # in the app: the arm's own twin, or its mirror
        return SimCameraSource.follow_twin(ctx.follow)
    session, keys = ctx.require_bus("camera source 'sim'")
    if ctx.option("task") is None:
        raise ConfigError("camera source 'sim' needs the arm node's task (--task)")
    return SimCameraSource.follow_bus(session, keys, ctx.spec,  # type: ignore[arg-type]
                                      _scene_args(ctx, "camera source 'sim'"),
                                      _scene(ctx, 320, 240), ctx.option("arm"))


def _remote_cameras(ctx: DeviceContext) -> CameraSource:
    from robograsp.nodes.remote_cameras import RemoteCameras

    session, keys = ctx.require_bus("camera source 'zenoh'")
    names = ctx.option("cameras")
    if names is None and ctx.follow is not None:  # the scene's cameras, by name
        names = ctx.follow.twin.cameras
    if not names:
        raise ConfigError("camera source 'zenoh' needs the camera names (--option "
                          "cameras=front,wrist)")
    if isinstance(names, str):
        names = tuple(n.strip() for n in names.split(",") if n.strip())
    return RemoteCameras(session, keys, tuple(names))


def _realsense(ctx: DeviceContext) -> CameraSource:
    from robograsp.hardware.realsense import RealSenseCamera, RealSenseConfig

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
register_arm_driver("zenoh", _remote_arm, "an arm node on the bus (the app's side)",
                    needs_bus=True, remote=True)
register_camera_source("sim", _sim_cameras, "the twin's cameras (in the app: the arm's "
                                            "scene; as a node: follows the arm node)")
register_camera_source("zenoh", _remote_cameras, "camera nodes on the bus (the app's side)",
                       needs_bus=True, remote=True)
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
