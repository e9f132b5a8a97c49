"""Shared fixtures. The MuJoCo twin is the test device: nothing here is mocked."""

from __future__ import annotations

import robograsp  # noqa: F401  (offscreen GL default before anything imports mujoco)

import atexit
import fcntl
import hashlib
import json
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


# What a detector that is "trained long enough" is trained on and how: a fresh clone (CI)
# trains it once, in about 2 minutes on 2 cores; a developer's later runs reuse it from the
# pytest cache until the code it depends on changes.
FOUND_DETECTOR = {"task": "pick_big", "episodes": 20, "seed": 11, "frames": 240,
                  "val_fraction": 0.25, "epochs": 16, "imgsz": 128, "batch": 8}
_FOUND_DETECTOR_CODE = ("robograsp/detection", "robograsp/tasks", "robograsp/sim",
                        "robograsp/experts", "robograsp/control", "robograsp/data",
                        "robograsp/collect.py", "robograsp/actions.py", "robograsp/geometry.py",
                        "robograsp/episode.py")


def _code_digest(root: Path, parts: tuple[str, ...]) -> str:
    h = hashlib.sha256()
    for part in parts:
        path = root / part
        for f in sorted(path.rglob("*.py") if path.is_dir() else [path]):
            if f.is_file():
                h.update(f.relative_to(root).as_posix().encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:16]


@pytest.fixture(scope="session")
def found_detector(request: pytest.FixtureRequest,
                   tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """A YOLO11n trained on PickBig long enough to find the big block (held-out mAP50
    0.98 and recall 36 of 37 on unseen episodes when this was set up): weights, its
    held-out mAP and the config. Cached in the pytest cache under a key of the config,
    the Ultralytics version and the source it depends on; a lock keeps two xdist workers
    from training it twice."""
    import ultralytics

    from robograsp.collect import CollectConfig, collect
    from robograsp.detection.export import ExportConfig, export_yolo_dataset
    from robograsp.detection.train import DetectorTrainConfig, train_detector

    root = Path(request.config.rootpath)
    key = hashlib.sha256(json.dumps([FOUND_DETECTOR, ultralytics.__version__,
                                     _code_digest(root, _FOUND_DETECTOR_CODE)])
                         .encode()).hexdigest()[:16]
    cache = (Path(request.config.cache.mkdir(f"found_detector-{key}"))
             if getattr(request.config, "cache", None) is not None  # -p no:cacheprovider
             else tmp_path_factory.mktemp("found_detector"))
    done = cache / "result.json"
    with (cache / ".lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # held until the other worker's training is saved
        if not done.is_file():
            c = FOUND_DETECTOR
            collect(CollectConfig(task=c["task"], episodes=c["episodes"], out=cache / "episodes",
                                  seed=c["seed"]), progress=False)
            data = export_yolo_dataset(ExportConfig(
                dirs=(cache / "episodes",), out=cache / "yolo", frames=c["frames"],
                val_fraction=c["val_fraction"])).data_yaml
            result = train_detector(DetectorTrainConfig(
                data=data, out=cache / "run", epochs=c["epochs"], imgsz=c["imgsz"],
                batch=c["batch"], seed=0), verbose=False)
            tmp = done.with_suffix(".tmp")
            tmp.write_text(json.dumps({**result.to_json(), "config": c}))
            tmp.replace(done)
    out = json.loads(done.read_text())
    out["weights"] = cache / "run" / "weights" / "best.pt"  # where this checkout keeps it
    return out
