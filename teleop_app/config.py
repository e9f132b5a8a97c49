"""The app's configuration: one dataclass, validated on construction, built by cli.py."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from robograsp.bus.protocol import check_name
from robograsp.bus.session import BusConfig
from robograsp.errors import ConfigError, unknown_choice
from robograsp.http_guard import HostRule
from robograsp.tasks.registry import get_task
from teleop_app.devices import camera_kinds, needs_bus, robot_kinds
from teleop_app.security import check_token
from teleop_app.server.certs import DEFAULT_CERT_DIR
from teleop_app.teleop.safety import SafetyConfig



@dataclass(frozen=True)
class AppConfig:
    """Options of `teleop-app` (see `teleop-app --help`).

    host: interface for the XR endpoint and the dashboard; off loopback a token is needed.
    token: None opens a loopback bind to every local process (`teleop-app` makes a token
    unless --no-token); allow_hosts: Host names the servers answer to beyond loopback names
    and the bound address (DNS-rebinding defence, robograsp/http_guard.py).
    port: dashboard (Viser) port; xr_port: headset page, WebSocket and /api/status.
    fps: camera and recording rate [Hz]; control_hz: control-loop rate [Hz];
    loop_priority: SCHED_FIFO priority of the control-loop thread where permitted (0: off).
    loop_process: run the control loop in its own process (its own GIL: dashboard tabs and
    the recorder cannot delay a tick); False runs it as a thread of the app (debugging).
    detector: grasp-detector weights (.pt) for the live overlay and recorded predictions.
    jobs_dir, max_jobs, data_roots: the jobs folder, jobs running at once, and the folders
    jobs may touch besides `out` and the jobs folder (docs/jobs.md).
    robot: the robot spec (built-in name or YAML); robot_kind: the arm driver (a name in
    robograsp/hardware/registry.py: "sim", the in-process twin; "zenoh", an arm node on the
    bus; or a lab's own); cameras: the camera source ("sim" renders the arm's scene, the
    twin or the zenoh arm's mirror; "zenoh", camera nodes; "realsense"; or a lab's own),
    default as robot_kind where that names a source, else "sim"; device_options: the
    driver's and source's settings (`--device-option KEY=VALUE`).
    bus: the zenoh session (default: listen on tcp/127.0.0.1:7447); arm: the arm's name on
    the bus (default the spec's); pose_from_bus: also take the XR pose stream from the bus.
    """

    sim: bool = True
    task: str = "pick_cup"
    target: str | None = None
    robot: str = "rg6"
    host: str = "127.0.0.1"
    port: int = 8080
    xr_port: int = 8443
    xr_http: bool = False
    token: str | None = None
    out: Path = Path("recordings")
    fps: float = 10.0
    control_hz: float = 200.0
    loop_priority: int = 10  # SCHED_FIFO priority of the control loop thread (0: normal)
    loop_process: bool = True  # the loop in a process of its own (False: a thread in the app)
    pose_ticks: bool = True  # answer each headset pose at once (False: at the next slot)
    # The safety filter's limits: workspace box, speeds, jump threshold and the watchdog.
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    seed: int = 0
    image_width: int = 320
    image_height: int = 240
    cert_dir: Path = DEFAULT_CERT_DIR
    detector: Path | None = None
    robot_kind: str = "sim"
    cameras: str | None = None
    bus: BusConfig | None = None
    arm: str | None = None
    pose_from_bus: bool = False
    device_options: tuple[tuple[str, str], ...] = ()
    jobs_dir: Path | None = None  # job folders (default: runs/ beside `out`); see jobs/
    max_jobs: int = 1  # jobs running at once (the rest queue)
    # Folders jobs may read and write besides `out` and the jobs folder (--data-root).
    data_roots: tuple[Path, ...] = ()
    allow_hosts: tuple[str, ...] = ()  # Host names beyond loopback and the bind address

    def __post_init__(self) -> None:
        # The registered kinds (robograsp/hardware/registry.py), read now: a script may
        # register its own driver or source before building the config.
        if self.robot_kind not in robot_kinds():
            raise ConfigError("--robot: " + unknown_choice("arm driver", self.robot_kind,
                                                           robot_kinds()))
        if self.camera_kind not in camera_kinds():
            raise ConfigError("--cameras: " + unknown_choice("camera source", self.camera_kind,
                                                             camera_kinds()))
        if self.arm is not None:
            check_name(self.arm, "--arm")
        task = get_task(self.task)
        if self.target is not None:
            task.target(self.target)
        for name in ("port", "xr_port"):
            value = getattr(self, name)
            if not 0 <= value <= 65535:
                raise ConfigError(f"--{name.replace('_', '-')} must be 0..65535, got {value}")
        if self.port == self.xr_port and self.port != 0:
            raise ConfigError(f"--port and --xr-port must differ (both {self.port})")
        if not 1.0 <= self.fps <= 60.0:
            raise ConfigError(f"--fps must be 1..60 Hz, got {self.fps}")
        if self.detector is not None and not Path(self.detector).is_file():
            raise ConfigError(f"--detector: weights file not found: {self.detector}")
        if self.max_jobs < 1:
            raise ConfigError(f"--max-jobs must be >= 1, got {self.max_jobs}")
        for root in self.data_roots:
            _check_data_root(Path(root))
        if self.token is not None:
            check_token(self.token, "--token")
        try:
            HostRule(self.host, self.allow_hosts)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None

    @property
    def camera_kind(self) -> str:
        if self.cameras is not None:
            return self.cameras
        return self.robot_kind if self.robot_kind in camera_kinds() else "sim"

    @property
    def uses_bus(self) -> bool:
        return needs_bus(self.robot_kind, self.camera_kind) or self.pose_from_bus

    @property
    def jobs_folder(self) -> Path:
        return self.jobs_dir or Path(self.out).parent / "runs"

    def bus_config(self) -> BusConfig:
        return self.bus or BusConfig.hub()


def _check_data_root(root: Path) -> None:
    """A --data-root opens a folder to every job: an existing folder, and not one that
    would open the whole disk or home (where keys and shell start-up files live)."""
    resolved = root.resolve()
    if not resolved.is_dir():
        raise ConfigError(f"--data-root: {root} is not an existing folder")
    if resolved == Path(resolved.anchor) or resolved == Path.home().resolve():
        raise ConfigError(f"--data-root: {root} would open {resolved} (the whole disk or "
                          "your home) to jobs; name the data folder itself, e.g. ~/data")
