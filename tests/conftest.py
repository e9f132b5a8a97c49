"""Shared fixtures. The MuJoCo twin is the test device: nothing here is mocked."""

from __future__ import annotations

import robograsp  # noqa: F401  (offscreen GL default before anything imports mujoco)

import atexit
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from robograsp.control.ik import IKController
from robograsp.sim.robot_spec import RobotSpec, load_robot_spec
from tests.chromium import browser  # noqa: F401  (one Chromium for the whole session)

# The network rule (tests/netguard/sitecustomize.py): this process and every Python child
# a test starts may reach loopback only; each attempt elsewhere is refused and logged.
NETGUARD_DIR = Path(__file__).resolve().parent / "netguard"
_NETGUARD_LOG = Path(tempfile.mkstemp(prefix="robograsp-netguard-", suffix=".log")[1])
atexit.register(_NETGUARD_LOG.unlink, missing_ok=True)
os.environ["ROBOGRASP_NETGUARD_LOG"] = str(_NETGUARD_LOG)
os.environ["PYTHONPATH"] = os.pathsep.join(
    [str(NETGUARD_DIR), *filter(None, [os.environ.get("PYTHONPATH")])])
sys.path.insert(0, str(NETGUARD_DIR))
import sitecustomize as _netguard  # noqa: E402  (the folder above, not site's)

_netguard.install()


@pytest.fixture(autouse=True)
def _loopback_only() -> Iterator[None]:
    """Fail the test that (or whose child processes) tried to reach a non-loopback address."""
    start = _NETGUARD_LOG.stat().st_size
    yield
    with _NETGUARD_LOG.open(encoding="utf-8") as f:
        f.seek(start)
        tried = f.read().strip()
    assert not tried, f"this test tried to reach beyond loopback:\n{tried}"


@pytest.fixture(scope="session")
def rg6() -> RobotSpec:
    return load_robot_spec("rg6")


@pytest.fixture(scope="session")
def rg6_ik(rg6: RobotSpec) -> IKController:
    return IKController(rg6)


@pytest.fixture(scope="session")
def tiny_detector(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Weights of a YOLO11n trained for 2 epochs on 5 PickGoods episodes: real weights for
    plumbing tests, not an accurate detector."""
    from robograsp.collect import CollectConfig, collect
    from robograsp.detection.export import ExportConfig, export_yolo_dataset
    from robograsp.detection.train import DetectorTrainConfig, train_detector

    root = tmp_path_factory.mktemp("tiny_detector")
    collect(CollectConfig(task="pick_goods", episodes=5, out=root / "episodes", seed=11),
            progress=False)
    data = export_yolo_dataset(ExportConfig(dirs=(root / "episodes",), out=root / "yolo",
                                            frames=30, val_fraction=0.4)).data_yaml
    return train_detector(DetectorTrainConfig(data=data, out=root / "run", epochs=2,
                                              imgsz=96, batch=8), verbose=False).weights
