"""A lab's own arm driver, added the documented way (docs/robots.md): one module plus an
entry point in an installed package. `robograsp arm-node --driver NAME` finds it, runs
it as a bus node in its own process, and the bus sees the driver's own state and moves
its arm; unknown names, broken plug-ins and bad options are refused by name."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from robograsp.bus.protocol import ArmCommand, ArmState, Keys
from robograsp.bus.receiver import Inbox
from robograsp.bus.session import BusConfig, open_session
from robograsp.errors import ConfigError
from robograsp.hardware.registry import (
    DeviceContext,
    arm_driver_names,
    build_arm_driver,
    parse_options,
)
from tests.teleop_app.conftest import free_port

REPO = Path(__file__).resolve().parents[2]

# The plug-in: a driver for a "bench" arm, here the twin underneath (the nearest real arm
# this machine has), which reports its bench label as a fault so the test can tell its
# state from the built-in driver's.
PLUGIN = '''
from robograsp.hardware.arm import DriverReading
from robograsp.hardware.sim_arm import SimArmConfig, SimArmDriver


class BenchArm(SimArmDriver):
    def __init__(self, spec, label):
        super().__init__(spec, SimArmConfig("pick_big"))
        self.label = label

    def read(self):
        r = super().read()
        return DriverReading(r.q, r.gripper, (*r.faults, "bench:" + self.label))


def make(ctx):
    return BenchArm(ctx.spec, ctx.option("label", required=True))
'''


def _install_plugin(root: Path, module: str, name: str, source: str) -> None:
    """What `pip install` leaves on sys.path for a package with one entry point."""
    (root / f"{module}.py").write_text(source)
    info = root / f"{module}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        f"[robograsp.arm_drivers]\n{name} = {module}:make\n")


def test_a_driver_from_an_installed_package_runs_as_an_arm_node(tmp_path: Path) -> None:
    _install_plugin(tmp_path, "bench_arm_plugin", "bench", PLUGIN)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = f"test-{uuid.uuid4().hex[:12]}"
    keys = Keys(prefix)
    hub = open_session(BusConfig(prefix, listen=(endpoint,)))
    env = {**os.environ,
           "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    log = open(tmp_path / "arm-node.log", "w")
    node = subprocess.Popen(
        [sys.executable, "-m", "robograsp.cli", "arm-node", "--driver", "bench",
         "--option", "label=bay-3", "--zenoh-prefix", prefix, "--zenoh-connect", endpoint],
        cwd=REPO, stdout=log, stderr=subprocess.STDOUT, env=env)
    seen: list[ArmState] = []
    inbox = Inbox(hub, keys.arm_state("rg6"), lambda raw: ArmState.decode(raw, 6), seen.append)
    pub = hub.declare_publisher(keys.arm_command("rg6"))

    def logged() -> str:
        return (tmp_path / "arm-node.log").read_text()[-2000:]
    try:
        deadline = time.monotonic() + 60.0
        while not seen:
            assert node.poll() is None, f"the arm node exited: {logged()}"
            assert time.monotonic() < deadline, f"no state from the bench arm: {logged()}"
            time.sleep(0.05)
        assert "bench:bay-3" in seen[-1].faults, seen[-1]  # the plug-in's state, not sim's
        target = seen[-1].q + np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
        for i in range(200):
            pub.put(ArmCommand(target, 0.0, i, time.time()).encode())
            if abs(seen[-1].q[0] - target[0]) < 0.01:
                break
            time.sleep(0.02)
        assert abs(seen[-1].q[0] - target[0]) < 0.01, (
            f"the bench arm did not follow the command: q0 {seen[-1].q[0]:.3f}, "
            f"target {target[0]:.3f}")
    finally:
        pub.undeclare()
        inbox.close()
        node.terminate()
        try:
            node.wait(timeout=10)
        except subprocess.TimeoutExpired:
            node.kill()
        log.close()
        hub.close()


def test_unknown_broken_and_misconfigured_drivers_are_refused_by_name(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from robograsp.sim.robot_spec import load_robot_spec

    _install_plugin(tmp_path, "broken_arm_plugin", "broken",
                    "import vendor_sdk_that_is_not_installed\n")
    _install_plugin(tmp_path, "bench_arm_plugin", "bench", PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert {"sim", "bench", "broken"} <= set(arm_driver_names())
    ctx = DeviceContext(load_robot_spec("rg6"), None, Keys("unused"), {})  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"unknown arm driver 'ur5'; valid choices: .*sim"):
        build_arm_driver("ur5", ctx)
    with pytest.raises(ConfigError, match=r"'broken' \(entry point broken_arm_plugin:make\) "
                                          r"failed to load: .*vendor_sdk_that_is_not"):
        build_arm_driver("broken", ctx)
    with pytest.raises(ConfigError, match=r"option 'label' is required"):
        build_arm_driver("bench", ctx)
    with pytest.raises(ConfigError, match=r"option seed='seven'"):
        build_arm_driver("sim", DeviceContext(ctx.spec, None, ctx.keys,  # type: ignore[arg-type]
                                            {"seed": "seven"}))
    with pytest.raises(ConfigError, match=r"--option 'address': expected KEY=VALUE"):
        parse_options(["address"])
    assert parse_options(["ip-address=10.0.0.2", "x=a=b"]) == {"ip_address": "10.0.0.2",
                                                              "x": "a=b"}
    # The app's end of the bus is a driver for the app, never a node of its own.
    assert "zenoh" in arm_driver_names() and "zenoh" not in arm_driver_names(node=True)
    with pytest.raises(ConfigError, match="needs the zenoh bus"):
        build_arm_driver("zenoh", ctx)
    from robograsp.cli import main
    assert main(["arm-node", "--driver", "zenoh"]) == 2
    assert "'zenoh' is not one" in capsys.readouterr().err
