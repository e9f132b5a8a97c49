"""Policy checkpoints: one file holds everything needed to run or resume a policy.

Layout of a run folder (`robograsp train --out RUN`):
    RUN/config.json              the policy and training config, data fingerprint
    RUN/metrics.jsonl            one JSON line per logged step: step, loss, lr, samples_per_s
    RUN/checkpoints/step_N.pt    every `checkpoint_every` steps and at the end
    RUN/checkpoints/last.pt      the newest of them (what --resume and `eval` load)

A checkpoint is a torch pickle of plain tensors and Python values (loadable with
`weights_only=True`): format, version, policy type, both configs, class vocabulary, cameras,
action layout, normalisers, model + EMA weights, optimiser and LR-scheduler state, step.
"""

from __future__ import annotations

import os
import pickle
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

from robograsp.errors import ConfigError
from robograsp.unpickle import refusal

if TYPE_CHECKING:
    import torch

FORMAT = "robograsp-policy"
VERSION = 1
CHECKPOINT_DIR = "checkpoints"
LAST = "last.pt"


class CheckpointError(ConfigError):
    """A checkpoint file is missing, unreadable, of another format or of the wrong policy."""


def resolve(path: str | Path) -> Path:
    """A checkpoint file, or a run folder (-> its checkpoints/last.pt)."""
    p = Path(path)
    if p.is_dir():
        p = p / CHECKPOINT_DIR / LAST
    if not p.is_file():
        raise CheckpointError(f"checkpoint {path}: no such file"
                              + (" (no checkpoints/last.pt in that run folder)"
                                 if Path(path).is_dir() else ""))
    return p


def save(state: dict[str, Any], run_dir: Path, step: int) -> Path:
    """Write step_N.pt atomically and point last.pt at it; returns the step file."""
    # torch is imported where a file is written or read, not with the module: the app
    # (teleop-app) names checkpoints and run folders at start-up without loading torch.
    import torch

    ckpt_dir = run_dir / CHECKPOINT_DIR
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    state = {"format": FORMAT, "version": VERSION, **state}
    path = ckpt_dir / f"step_{step:07d}.pt"
    for target in (path, ckpt_dir / LAST):
        tmp = target.with_suffix(".pt.tmp")
        with open(tmp, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    return path


def load(path: str | Path, expect_policy: str | None = None,
         map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load and validate a checkpoint; `expect_policy` ("dp"/"robograsp") must match."""
    import torch

    p = resolve(path)
    try:
        # weights_only: tensors and plain values only. A pickle that names any other
        # callable (os.system, a class of the sender's) is refused before it can run.
        with warnings.catch_warnings():  # torch's note on a foreign pickle protocol
            warnings.filterwarnings("ignore", message="Detected pickle protocol")
            state = torch.load(p, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        reason = refusal(exc) or "not a pickle of tensors"
        if reason.startswith("unpickling it would call"):
            raise CheckpointError(f"checkpoint {p}: refused ({reason}): it holds more "
                                  "than tensors and plain values and could run code if "
                                  "unpickled, so it was not loaded") from None
        # Junk bytes and foreign pickle opcodes alike: nothing was run, nothing loaded.
        raise CheckpointError(f"checkpoint {p}: unreadable, not loaded ({reason}); a "
                              "RoboGrasp checkpoint holds only tensors and plain "
                              "values") from None
    except Exception as exc:  # noqa: BLE001 - a truncated or foreign file raises many types
        lines = str(exc).strip().splitlines()
        raise CheckpointError(f"checkpoint {p}: unreadable ({type(exc).__name__}: "
                              f"{lines[0] if lines else ''})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {p}: not a RoboGrasp policy checkpoint")
    if state.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {p}: version {state.get('version')!r}, this "
                              f"RoboGrasp reads version {VERSION}")
    if expect_policy is not None and state["policy"] != expect_policy:
        raise CheckpointError(f"checkpoint {p} is a {state['policy']!r} policy, but "
                              f"{expect_policy!r} was asked for")
    state["path"] = str(p)
    return state
