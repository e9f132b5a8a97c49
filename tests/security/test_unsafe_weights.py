"""No unpickling of untrusted weights: a `.pt` that would run code is refused, unread.

Each file is crafted the way an attacker would: a pickle whose `__reduce__` calls
`os.system("touch MARKER")`, saved with torch.save or plain pickle and named best.pt /
last.pt, and a real Ultralytics checkpoint (one our own `detector train` wrote) with such
an object slipped inside. Each is loaded through every path that takes weights: the
detector class (live overlay, policy-run panel, eval), the `detector label` and
`detector train --weights` command lines, `teleop-app --detector`, and the policy
checkpoint loader (`eval --checkpoint`, the policy-run panel). Each time the marker file
must not exist, the error must name the file, and a command line must end with one line
(exit 2, RoboGrasp's status for a refused input) and no traceback. Every crafted file is
first proven live: loading its twin with plain `torch.load` does create a marker.
"""

from __future__ import annotations

import os
import pickle
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from robograsp.detection.detector import GraspDetector
from robograsp.detection.offline import UnsafeWeightsError
from robograsp.policies import checkpoint
from robograsp.policies.policy import Policy

pytestmark = pytest.mark.slow  # the tiny_detector fixture trains a YOLO11n

BIN = Path(sys.executable).parent


class RunsCode:
    """What an attacker pickles: unpickling it runs a shell command."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (os.system, (f"touch {self.marker}",))


def craft(kind: str, path: Path, marker: Path, genuine: Path) -> Path:
    """Write an attacker's weights file of `kind` at `path`, creating `marker` on load."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "torch.save":
        torch.save(RunsCode(marker), path)
    elif kind == "pickle":
        with open(path, "wb") as f:
            pickle.dump({"model": RunsCode(marker), "train_args": {}}, f)
    elif kind == "inside a real checkpoint":
        # Our own trained weights (trusted, so a full load is fine here) with one extra
        # object: everything else about the file is a genuine YOLO checkpoint.
        ckpt = torch.load(genuine, map_location="cpu", weights_only=False)
        ckpt["train_args"] = {**ckpt["train_args"], "callbacks": RunsCode(marker)}
        torch.save(ckpt, path)
    else:
        raise ValueError(kind)
    return path


KINDS = ("torch.save", "pickle", "inside a real checkpoint")
# The CLIs reach the same loader as GraspDetector, which meets all three kinds above; each
# CLI run costs a process start with torch and Ultralytics, so they meet two.
CLI_KINDS = pytest.mark.parametrize("evil", ("torch.save", "inside a real checkpoint"),
                                    indirect=True)


@pytest.fixture(scope="module")
def proven(tmp_path_factory: pytest.TempPathFactory, tiny_detector: Path) -> set[str]:
    """The kinds of crafted file shown to run code when loaded without the safe loader:
    one file of each kind, all loaded in one process (a process start with torch costs
    seconds; the proof is of `craft`, the same for every test)."""
    folder = tmp_path_factory.mktemp("proof")
    files = {kind: craft(kind, folder / f"{i}" / "best.pt", folder / f"marker{i}",
                         tiny_detector) for i, kind in enumerate(KINDS)}
    unsafe = ("import sys, torch\n"
              "for path in sys.argv[1:]:\n"
              "    try: torch.load(path, weights_only=False)\n"
              "    except Exception: pass\n")
    subprocess.run([sys.executable, "-c", unsafe, *map(str, files.values())],
                   capture_output=True, timeout=120, check=False)
    return {kind for i, kind in enumerate(KINDS) if (folder / f"marker{i}").exists()}


@pytest.fixture(params=KINDS)
def evil(request: pytest.FixtureRequest, tmp_path: Path, tiny_detector: Path,
         proven: set[str]) -> tuple[Path, Path]:
    """(best.pt, marker) for one kind of crafted file, proven to run code when loaded
    without the safe loader."""
    assert request.param in proven, (
        f"a crafted {request.param!r} file does not run code: the test would prove nothing")
    marker = tmp_path / "MARKER"
    return craft(request.param, tmp_path / "downloads" / "best.pt", marker, tiny_detector), \
        marker


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    # ULTRALYTICS_SAFE_LOAD=0 in the environment must not turn the safe loader off.
    full = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    full.update({"ULTRALYTICS_SAFE_LOAD": "0", **(env or {})})
    return subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True,
                          timeout=600, env=full, check=False)


def _refused(proc: subprocess.CompletedProcess[str], path: Path, marker: Path) -> None:
    assert not marker.exists(), f"the weights ran code:\n{proc.stderr[-2000:]}"
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert str(path) in proc.stderr and "refused" in proc.stderr, proc.stderr[-2000:]


# --- the detector class: live overlay, policy-run panel, eval --detector -------------------
def test_grasp_detector_refuses_code(evil: tuple[Path, Path]) -> None:
    path, marker = evil
    with pytest.raises(UnsafeWeightsError) as refused:
        GraspDetector(path)
    message = str(refused.value)
    assert str(path) in message and "refused" in message
    # The reason: the global it would have called, or the pickle opcode it cannot check
    # (plain pickle.dump's protocol 4 framing, which torch's weights-only reader refuses).
    assert "posix.system" in message or "cannot check it" in message, message
    assert not marker.exists()


def test_safe_loading_holds_whatever_the_environment_and_import_order(
        evil: tuple[Path, Path]) -> None:
    """Ultralytics imported first, with ULTRALYTICS_SAFE_LOAD=0: still refused."""
    path, marker = evil
    script = ("import sys, ultralytics.nn.tasks\n"
              "from robograsp.detection.detector import GraspDetector\n"
              "from robograsp.detection.offline import UnsafeWeightsError\n"
              "try:\n    GraspDetector(sys.argv[1])\n"
              "except UnsafeWeightsError as exc:\n    print('refused:', exc)\n")
    proc = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True,
                          text=True, timeout=300, check=False,
                          env={**os.environ, "ULTRALYTICS_SAFE_LOAD": "0"})
    assert not marker.exists(), proc.stderr[-2000:]
    assert proc.stdout.startswith("refused:") and str(path) in proc.stdout, proc.stderr


# --- the command lines (what a job runs) ----------------------------------------------------
@CLI_KINDS
def test_detector_label_refuses_code(evil: tuple[Path, Path], tiny_detector: Path) -> None:
    path, marker = evil
    episodes = tiny_detector.parents[2] / "episodes"
    before = {p: p.read_bytes() for p in episodes.glob("*.hdf5")}
    proc = _cli("robograsp", "detector", "label", str(episodes), "--weights", str(path))
    _refused(proc, path, marker)
    assert {p: p.read_bytes() for p in episodes.glob("*.hdf5")} == before


@CLI_KINDS
def test_detector_train_weights_refuses_code(evil: tuple[Path, Path], tiny_detector: Path,
                                             tmp_path: Path) -> None:
    path, marker = evil
    data = tiny_detector.parents[2] / "yolo" / "data.yaml"
    out = tmp_path / "finetune"
    proc = _cli("robograsp", "detector", "train", "--data", str(data), "--weights", str(path),
                "--epochs", "1", "--imgsz", "96", "--out", str(out))
    _refused(proc, path, marker)
    assert not (out / "weights").exists()


@CLI_KINDS
def test_teleop_app_detector_refuses_code(evil: tuple[Path, Path], tmp_path: Path) -> None:
    """The live overlay: `teleop-app --detector F` stops at start-up with one line."""
    path, marker = evil
    ports = []
    for _ in range(2):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            ports.append(str(s.getsockname()[1]))
    proc = _cli("teleop-app", "--sim", "--task", "pick_goods", "--port", ports[0],
                "--xr-port", ports[1], "--xr-http", "--out", str(tmp_path / "rec"),
                "--cert-dir", str(tmp_path / "certs"), "--detector", str(path))
    _refused(proc, path, marker)


# --- datasets that would run code -----------------------------------------------------------
def test_data_yaml_download_entry_is_refused(tiny_detector: Path, tmp_path: Path) -> None:
    """Ultralytics exec()s a data.yaml's `download` entry when a split is missing."""
    marker = tmp_path / "MARKER"
    data = tmp_path / "data.yaml"
    data.write_text(yaml.safe_dump({
        "path": str(tiny_detector.parents[2] / "yolo"), "train": "images/train",
        "val": "images/val", "names": {0: "x"},
        "download": f"open({str(marker)!r}, 'w').close()"}))
    proc = _cli("robograsp", "detector", "train", "--data", str(data), "--epochs", "1",
                "--imgsz", "96", "--out", str(tmp_path / "run"))
    assert proc.returncode == 2 and "'download'" in proc.stderr and str(data) in proc.stderr
    assert "Traceback" not in proc.stderr and not marker.exists()


# --- weights our own tools wrote still load --------------------------------------------------
def test_our_own_detector_weights_still_load(tiny_detector: Path, tmp_path: Path) -> None:
    detector = GraspDetector(tiny_detector)
    assert detector.detect([np.zeros((240, 320, 3), np.uint8)]).shape == (1, 6)
    # ... and fine-tune from: `detector train --weights` with the safe loader forced on, on
    # a copy of the dataset where an attacker left a label cache (Ultralytics unpickles
    # labels/*.cache with np.load(allow_pickle=True)): it is dropped unread.
    yolo = tmp_path / "yolo"
    shutil.copytree(tiny_detector.parents[2] / "yolo", yolo)
    spec = yaml.safe_load((yolo / "data.yaml").read_text())
    (yolo / "data.yaml").write_text(yaml.safe_dump({**spec, "path": str(yolo)}))
    marker, proof = tmp_path / "MARKER", tmp_path / "proof_marker"
    for target, path in ((proof, tmp_path / "proof.cache"),
                         (marker, yolo / "labels" / "train.cache")):
        with open(path, "wb") as f:
            np.save(f, np.array({"labels": RunsCode(target)}, dtype=object), allow_pickle=True)
    unsafe = "import sys, numpy; numpy.load(sys.argv[1], allow_pickle=True)"
    subprocess.run([sys.executable, "-c", unsafe, str(tmp_path / "proof.cache")],
                   check=False, capture_output=True, timeout=120)
    assert proof.exists(), "the crafted cache does not run code: the test would prove nothing"
    proc = _cli("robograsp", "detector", "train", "--data", str(yolo / "data.yaml"),
                "--weights", str(tiny_detector), "--epochs", "1", "--imgsz", "96",
                "--batch", "8", "--out", str(tmp_path / "finetune"), "--json")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "finetune" / "weights" / "best.pt").is_file()
    assert not marker.exists(), "the planted label cache ran code"


# --- policy checkpoints: torch.load(weights_only=True) -------------------------------------
@pytest.mark.parametrize("kind", ("torch.save", "pickle"))
def test_policy_checkpoint_refuses_code(kind: str, tmp_path: Path) -> None:
    marker = tmp_path / "MARKER"
    run = tmp_path / "run"
    last = craft(kind, run / checkpoint.CHECKPOINT_DIR / checkpoint.LAST, marker, Path())
    # Refused by name (a callable) or unparsed (an opcode the safe unpickler lacks).
    with pytest.raises(checkpoint.CheckpointError, match="refused|not loaded") as refused:
        checkpoint.load(run)
    assert str(last) in str(refused.value) and not marker.exists()
    with pytest.raises(checkpoint.CheckpointError):  # what the policy-run panel calls
        Policy.load(run)
    assert not marker.exists()
    proc = _cli("robograsp", "eval", "--checkpoint", str(run), "--task", "pick_big",
                "--episodes", "1")
    assert not marker.exists() and proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr and str(last) in proc.stderr, proc.stderr[-2000:]


def test_our_own_policy_checkpoint_loads_weights_only(tmp_path: Path) -> None:
    """A checkpoint as `robograsp train` saves it loads through the weights-only loader."""
    from dataclasses import replace

    from robograsp.collect import CollectConfig, collect
    from robograsp.policies.config import preset
    from robograsp.policies.train import train_policy

    episodes = tmp_path / "episodes"
    collect(CollectConfig(task="pick_big", episodes=2, out=episodes, seed=3), progress=False)
    chosen = preset("quick", "dp")
    result = train_policy([episodes], chosen.policy,
                          replace(chosen.train, steps=2, num_threads=1), tmp_path / "run",
                          progress=False)
    torch.load(result.checkpoint, map_location="cpu", weights_only=True)  # no exception
    state = checkpoint.load(tmp_path / "run")
    assert state["policy"] == "dp" and state["step"] == 2
