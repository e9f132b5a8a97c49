"""Shared fixtures. The MuJoCo twin is the test device: nothing here is mocked."""

from __future__ import annotations

import robograsp  # noqa: F401  (offscreen GL default before anything imports mujoco)

from pathlib import Path

import pytest

from robograsp.control.ik import IKController
from robograsp.sim.robot_spec import RobotSpec, load_robot_spec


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
