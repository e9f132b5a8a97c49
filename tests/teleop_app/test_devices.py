"""A lab's own arm driver and camera source, registered by name, run inside the app: the
one hardware layer (robograsp/hardware/) serves the app as it serves the nodes.

The arm stands in for a physical one: it runs a twin of its own out of the app's sight
(as a servo controller would) and keeps no scene, so the app mirrors the measured joints
for the tool pose and the 3D view. The camera renders synthetic frames of its own size.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from robograsp.errors import ConfigError
from robograsp.geometry import FloatArray
from robograsp.hardware.arm import ArmDriver, DriverReading
from robograsp.hardware.camera import CameraImage, CameraSource
from robograsp.hardware.registry import (
    DeviceContext,
    register_arm_driver,
    register_camera_source,
)
from robograsp.hardware.sim_arm import SimArmConfig, SimArmDriver
from robograsp.sim.robot_spec import load_robot_spec
from teleop_app.devices import build_robot
from tests.teleop_app.conftest import start_app


class LabArm(ArmDriver):
    """An arm whose controller the app cannot see into: joints in, joints out."""

    def __init__(self, ctx: DeviceContext) -> None:
        # The hidden controller: the twin's physics, never handed to the app.
        self._hidden = SimArmDriver(ctx.spec, SimArmConfig("pick_big"))  # type: ignore[arg-type]
        self.n_joints = self._hidden.n_joints
        self.commands = 0

    def start(self) -> None:
        self._hidden.start()

    def stop(self) -> None:
        self._hidden.stop()

    def read(self) -> DriverReading:
        return self._hidden.read()

    def command(self, q: FloatArray, gripper: float) -> None:
        self.commands += 1
        self._hidden.command(q, gripper)

    def true_tool_position(self) -> FloatArray:
        with self._hidden.lock:
            return self._hidden.twin.ee_pose().pos.copy()


class ShortArm(LabArm):
    def __init__(self, ctx: DeviceContext) -> None:
        super().__init__(ctx)
        self.n_joints = 5  # not the spec's six


class LabCamera(CameraSource):
    """Two synthetic 160x120 cameras; each frame's first pixel counts the captures."""

    camera_names = ("front", "wrist")

    def __init__(self, ctx: DeviceContext) -> None:
        self.captures = 0
        self.thread: str | None = None
        self.intrinsics = np.array([[100.0, 0, 80], [0, 100.0, 60], [0, 0, 1]])

    def start(self) -> None:
        self.thread = threading.current_thread().name

    def stop(self) -> None:
        pass

    def capture(self) -> list[CameraImage]:
        self.captures += 1
        rgb = np.zeros((120, 160, 3), np.uint8)
        rgb[0, 0] = self.captures % 256
        return [CameraImage(c, rgb, self.intrinsics, time.time()) for c in self.camera_names]


BUILT: dict[str, object] = {}


def _keep(factory: Callable[[DeviceContext], object], name: str) -> Callable[..., object]:
    def make(ctx: DeviceContext) -> object:
        BUILT[name] = factory(ctx)
        return BUILT[name]
    return make


register_arm_driver("test_lab_arm", _keep(LabArm, "arm"), "tests: an arm with no scene")
register_arm_driver("test_short_arm", _keep(ShortArm, "short"), "tests: five joints")
register_camera_source("test_lab_camera", _keep(LabCamera, "camera"), "tests: synthetic")


def _wait(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def test_a_registered_arm_runs_in_the_app_and_the_gizmo_moves_it(tmp_path: Path) -> None:
    app = start_app(tmp_path, robot_kind="test_lab_arm")
    try:
        arm = BUILT["arm"]
        assert isinstance(arm, LabArm)
        assert app.status()["robot"] == "test_lab_arm"
        start = arm.true_tool_position()
        goal = app.loop.status().target.pos + np.array([0.05, 0.0, 0.0])
        app.loop.set_gizmo_target(goal)
        _wait(lambda: np.linalg.norm(arm.true_tool_position() - goal) < 3e-3, 10.0,
              "the lab arm's own tool to reach the gizmo's goal")
        assert arm.commands > 0
        assert np.linalg.norm(arm.true_tool_position() - start) > 0.04
        # The app knows where the tool is only from the measured joints (its mirror's
        # forward kinematics), and that agrees with the arm's own controller.
        state = app.robot.read_state()
        assert np.linalg.norm(state.ee_pose.pos - arm.true_tool_position()) < 2e-3
        # The cameras render the mirror: the snapshot shows the arm where it is.
        _wait(lambda: app.rig.latest() is not None and np.linalg.norm(
            app.rig.latest().ee_pose[:3] - arm.true_tool_position()) < 3e-3, 5.0,
              "a camera snapshot of the moved arm")
        # A physical scene is the operator's to reset; a new task needs a restart.
        app.robot.reset_scene()
        with pytest.raises(ConfigError, match="restart teleop-app with --task"):
            app.robot.reset_scene("pick_cup")
    finally:
        app.stop()


def test_a_registered_camera_is_recorded_at_its_own_size(tmp_path: Path) -> None:
    app = start_app(tmp_path, cameras="test_lab_camera")
    try:
        camera = BUILT["camera"]
        assert isinstance(camera, LabCamera)
        _wait(lambda: camera.captures >= 3 and app.rig.latest() is not None, 10.0,
              "three captures")
        assert camera.thread == "cameras-test_lab_camera"  # started on the rig's thread
        snapshot = app.rig.latest()
        assert snapshot is not None
        assert set(snapshot.images) == {"front", "wrist"}
        assert snapshot.images["front"].shape == (120, 160, 3)  # not the scene's 320x240
        assert int(snapshot.images["front"][0, 0, 0]) > 0
        assert app.rig.image_size("front") == (160, 120)
        np.testing.assert_allclose(app.rig.intrinsics("wrist"), camera.intrinsics)
    finally:
        app.stop()


def test_a_driver_that_does_not_fit_the_spec_is_refused_by_name(tmp_path: Path) -> None:
    from teleop_app.devices import DeviceContext as AppContext
    from robograsp.sim.scene import SceneConfig

    ctx = AppContext(load_robot_spec("rg6"), "pick_big", None, 0, SceneConfig(), 10.0)
    with pytest.raises(ConfigError, match=r"test_short_arm: the driver has 5 joints, the "
                                          r"robot spec 'rg6' 6"):
        build_robot("test_short_arm", ctx)
    with pytest.raises(ConfigError, match=r"arm driver.*'nope'.*test_lab_arm"):
        build_robot("nope", ctx)
    with pytest.raises(ConfigError, match="--robot: .*'nope'"):
        start_app(tmp_path, robot_kind="nope")


class JitteryCameras(CameraSource):
    """Two 30 fps cameras: `front` a few ms ahead of the rig's slots, `top` landing right
    on them, a few ms early or late at random (as a camera node's frames arrive)."""

    camera_names = ("front", "top")

    def __init__(self) -> None:
        self.t0 = 0.0
        self.sent = {"front": -1, "top": -1}
        rng = np.random.default_rng(0)
        self.jitter = rng.uniform(-0.003, 0.003, 10_000)

    def start(self) -> None:
        self.t0 = time.monotonic()

    def stop(self) -> None:
        pass

    def capture(self) -> list[CameraImage]:
        now = time.monotonic() - self.t0
        out = []
        for camera, offset in (("front", -0.008), ("top", 0.0)):
            k = int(now * 30.0 + 1e-9)  # the newest frame index that may have arrived
            while k >= 0 and k / 30.0 + offset + (self.jitter[k] if camera == "top" else 0) > now:
                k -= 1
            if k > self.sent[camera]:
                self.sent[camera] = k
                rgb = np.full((48, 64, 3), k % 256, np.uint8)
                out.append(CameraImage(camera, rgb, np.eye(3), time.time()))
        return out


def test_a_snapshot_waits_for_a_camera_that_is_a_moment_late() -> None:
    """Frames that land a few ms after the rig's slot are recorded in that slot, not
    repeated now and skipped next time: every frame of every camera is in one snapshot."""
    from teleop_app.devices import sim_robot
    from teleop_app.devices.rig import CameraRig

    robot = sim_robot(load_robot_spec("rg6"), "pick_big")
    source = JitteryCameras()
    rig = CameraRig(source, robot, "jittery", fps=30.0)
    seen: dict[str, list[int]] = {"front": [], "top": []}
    rig.add_listener(lambda snap: [seen[c].append(int(snap.images[c][0, 0, 0]))
                                   for c in seen])
    robot.connect()
    rig.start()
    try:
        time.sleep(3.0)
    finally:
        rig.stop()
        robot.disconnect()
    n = len(seen["top"])
    assert n >= 70
    repeats = {c: sum(1 for a, b in zip(v[1:], v[2:]) if a == b) for c, v in seen.items()}
    assert repeats["top"] <= 0.05 * n, (repeats, seen["top"][:40])
    assert rig.repeats.get("top", 0) <= 0.05 * n + 2


def test_a_camera_the_scene_does_not_know_has_no_intrinsics_before_its_first_image() -> None:
    """Recording opens each camera's metadata from its intrinsics; a camera that has sent
    nothing yet and that the scene does not name is refused with its name, not guessed."""
    from teleop_app.devices import sim_robot
    from teleop_app.devices.rig import CameraRig
    from teleop_app.devices.robot import DeviceNotConnectedError

    robot = sim_robot(load_robot_spec("rg6"), "pick_big")
    rig = CameraRig(JitteryCameras(), robot, "jittery", fps=30.0)
    np.testing.assert_allclose(rig.intrinsics("front"), robot.twin.intrinsics("front"))
    with pytest.raises(DeviceNotConnectedError, match="camera 'top' has sent no image yet"):
        rig.intrinsics("top")
