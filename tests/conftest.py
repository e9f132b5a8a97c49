"""Shared fixtures. The MuJoCo twin is the test device: nothing here is mocked."""

from __future__ import annotations

import robograsp  # noqa: F401  (offscreen GL default before anything imports mujoco)

import atexit
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from robograsp.control.ik import IKController
from robograsp.sim.robot_spec import RobotSpec, load_robot_spec
from tests.cached import cached_build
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


@pytest.fixture(autouse=True)
def _normal_scheduling() -> Iterator[None]:
    """Fail the test that left this process's main thread under a real-time policy, and put
    it back. Every process a test starts afterwards inherits the policy: a worker left at
    SCHED_FIFO 99 (PyAV's AV1 encoder did that, tests/data/test_video_scheduling.py) runs
    its later loop processes, training jobs and Chromium above every control loop on the
    machine, and the other worker's tests fail for no reason of their own."""
    if not hasattr(os, "sched_getscheduler"):
        yield
        return
    yield
    policy, priority = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    if policy != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        pytest.fail(f"this test left the test process under scheduling policy {policy} "
                    f"(priority {priority}); every process started from it would inherit it")


@pytest.fixture(scope="session")
def rg6() -> RobotSpec:
    return load_robot_spec("rg6")


@pytest.fixture(scope="session")
def rg6_ik(rg6: RobotSpec) -> IKController:
    return IKController(rg6)


# The source a trained detector fixture depends on: a change here rebuilds it.
_DETECTOR_CODE = ("robograsp/detection", "robograsp/tasks", "robograsp/sim",
                  "robograsp/experts", "robograsp/control", "robograsp/data",
                  "robograsp/collect.py", "robograsp/actions.py", "robograsp/geometry.py",
                  "robograsp/episode.py")


def _train_detector(folder: Path, c: dict[str, Any]) -> dict[str, object]:
    """A detector fixture's build, per its spec `c`: expert episodes into `folder/episodes`,
    a YOLO dataset into `folder/yolo`, YOLO11n trained into `folder/run`."""
    from robograsp.collect import CollectConfig, collect
    from robograsp.detection.export import ExportConfig, export_yolo_dataset
    from robograsp.detection.train import DetectorTrainConfig, train_detector

    collect(CollectConfig(task=c["task"], episodes=c["episodes"], out=folder / "episodes",
                          seed=c["seed"]), progress=False)
    data = export_yolo_dataset(ExportConfig(
        dirs=(folder / "episodes",), out=folder / "yolo", frames=c["frames"],
        val_fraction=c["val_fraction"])).data_yaml
    result = train_detector(DetectorTrainConfig(
        data=data, out=folder / "run", epochs=c["epochs"], imgsz=c["imgsz"],
        batch=c["batch"], seed=0), verbose=False)
    return {**result.to_json(), "config": c}


# Real weights for plumbing tests, not an accurate detector: five test files use them, so
# both xdist workers would each train it; built once into the pytest cache instead.
TINY_DETECTOR = {"task": "pick_goods", "episodes": 5, "seed": 11, "frames": 30,
                 "val_fraction": 0.4, "epochs": 2, "imgsz": 96, "batch": 8}


@pytest.fixture(scope="session")
def tiny_detector(request: pytest.FixtureRequest,
                  tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Weights of a YOLO11n trained for 2 epochs on 5 PickGoods episodes, in
    `run/weights/best.pt` of a folder that also holds its `episodes` and `yolo` dataset
    (tests read those; none may change them: the folder is shared through the cache)."""
    folder, _ = cached_build(request, tmp_path_factory, "tiny_detector", TINY_DETECTOR,
                             _DETECTOR_CODE, lambda f: _train_detector(f, TINY_DETECTOR))
    return folder / "run" / "weights" / "best.pt"


# What a detector that is "trained long enough" is trained on and how: a fresh clone (CI)
# trains it once, in about 2.5 minutes on 2 cores; a developer's later runs reuse it from the
# pytest cache until the code it depends on changes.
# 30 episodes rather than 20 (same epochs): on the home scenes of 60 unseen placements the
# 20-episode model found the block in 46 and this one in 59.
FOUND_DETECTOR = {"task": "pick_big", "episodes": 30, "seed": 11, "frames": 360,
                  "val_fraction": 0.25, "epochs": 16, "imgsz": 128, "batch": 8}


@pytest.fixture(scope="session")
def found_detector(request: pytest.FixtureRequest,
                   tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """A YOLO11n trained on PickBig long enough to find the big block (held-out mAP50
    0.99 when this was set up, and the block found at IoU >= 0.5 in 59 of 60 home scenes
    of unseen placements): weights, its
    held-out mAP and the config, built once into the pytest cache (tests/cached.py)."""
    folder, out = cached_build(request, tmp_path_factory, "found_detector", FOUND_DETECTOR,
                               _DETECTOR_CODE, lambda f: _train_detector(f, FOUND_DETECTOR))
    out["weights"] = folder / "run" / "weights" / "best.pt"  # where this checkout keeps it
    return out
