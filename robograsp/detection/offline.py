"""Ultralytics, strictly offline and with safe checkpoint loading.

Offline: no hub, no telemetry, no downloads or lookups (fonts, weights, data). Safe loading: every
`.pt` Ultralytics opens is unpickled with `torch.load(weights_only=True)` against its
allow-list of model classes, and model YAMLs are parsed without `eval()`, so a weights file
that would run code when unpickled is refused instead of run (docs/detector.md, "Safe
weights").

Import Ultralytics through `ultralytics_yolo()` only, and load weights through
`load_yolo()`: the switches are read when the package is first imported, and are forced
here whatever the user's environment says (`ULTRALYTICS_SAFE_LOAD=0` does not turn the
safe loader off).
"""

from __future__ import annotations

import inspect
import os
import warnings
from pathlib import Path
from typing import Any

from robograsp.errors import ConfigError
from robograsp.unpickle import refusal

CONFIG_DIR = Path.home() / ".config" / "robograsp" / "ultralytics"


class UnsafeWeightsError(ConfigError):
    """A weights file holds objects outside the YOLO checkpoint format: unpickling it could
    run code, so it is refused unread."""


def ultralytics_yolo() -> Any:
    """The `YOLO` class, with Ultralytics configured never to touch the network and to load
    checkpoints only with its restricted (weights-only) unpickler."""
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_CONFIG_DIR", str(CONFIG_DIR))
    os.environ.setdefault("YOLO_VERBOSE", "False")
    # Forced, not setdefault: safety must not depend on the caller's environment. Also
    # seen by any subprocess Ultralytics starts (e.g. a DDP worker).
    os.environ["ULTRALYTICS_SAFE_LOAD"] = "1"
    CONFIG_DIR.mkdir(parents=True, exist_ok=True)
    from ultralytics import YOLO, settings

    _force_safe_load()
    _no_font_lookups()
    # Only keys this Ultralytics version knows (settings.update rejects unknown ones).
    wanted = {"sync": False, "wandb": False, "mlflow": False, "tensorboard": False,
              "clearml": False, "comet": False, "dvc": False, "neptune": False,
              "raytune": False, "vscode_msg": False, "openvino_msg": False}
    settings.update({k: v for k, v in wanted.items() if k in settings})
    return YOLO


def _force_safe_load() -> None:
    """Turn Ultralytics' restricted loading on for this process.

    `ULTRALYTICS_SAFE_LOAD` is read once, when `ultralytics.utils` is first imported, and
    copied into `ultralytics.nn.tasks`; an Ultralytics imported earlier in this process
    (by other code, before the variable was set) would have read it as off. Both copies
    are set here, so every `load_checkpoint` / `torch_safe_load` (YOLO(path), the
    trainer's own reloads) runs with `safe_only=True` and `parse_model` without eval().
    """
    import ultralytics
    import ultralytics.utils as ul_utils
    from ultralytics.nn import tasks

    safe_load = getattr(tasks, "_SafeLoad", None)
    if (safe_load is None or not hasattr(tasks, "SAFE_LOAD")
            or "safe_only" not in inspect.signature(tasks.torch_safe_load).parameters):
        raise ConfigError(f"Ultralytics {ultralytics.__version__} has no safe checkpoint "
                          "loading (torch_safe_load(..., safe_only=True)); RoboGrasp "
                          "refuses to unpickle weights with it: install ultralytics 8.4")
    if not safe_load.SUPPORTED:
        raise ConfigError("Ultralytics' safe checkpoint loading needs torch >= 2.6; "
                          "RoboGrasp refuses to unpickle weights without it")
    ul_utils.SAFE_LOAD = True
    tasks.SAFE_LOAD = True


def _no_font_lookups() -> None:
    """Cut Ultralytics' font fetch: `check_font` (called on every dataset check) asks
    github.com for Arial.ttf with `requests.head` when the font is not in its config dir,
    whatever YOLO_OFFLINE says. RoboGrasp never plots with Ultralytics (plots=False; boxes
    are drawn by detection/draw.py), so a font already there is used and none is fetched."""
    import ultralytics.data.utils as data_utils
    from ultralytics.utils import checks, plotting

    if getattr(checks.check_font, "robograsp_offline", False):
        return
    original = checks.check_font

    def local_font(font: str = "Arial.ttf") -> Path | None:
        file = Path(checks.USER_CONFIG_DIR) / Path(font).name
        return file if file.exists() else None

    local_font.robograsp_offline = True  # type: ignore[attr-defined]
    for module in (checks, data_utils, plotting):
        if getattr(module, "check_font", None) is original:
            module.check_font = local_font  # type: ignore[attr-defined]


def load_yolo(path: str | Path, what: str = "weights") -> Any:
    """A `YOLO` model from a local `.pt`, loaded safely.

    what: how errors name the file (e.g. "--weights", "detector weights").
    Raises UnsafeWeightsError for a file whose pickle references anything outside the
    YOLO checkpoint format (the code it would have run never runs), ConfigError for a
    missing, damaged or foreign file; both name `path`.
    """
    p = Path(path)
    if p.suffix != ".pt" or not p.is_file():
        raise ConfigError(f"{what} not found (a local .pt file): {p}")
    yolo = ultralytics_yolo()
    try:
        with warnings.catch_warnings():  # torch's note on a foreign pickle protocol: noise
            warnings.filterwarnings("ignore", message="Detected pickle protocol")
            return yolo(str(p), task="detect")
    except Exception as exc:  # noqa: BLE001 - torch/ultralytics raise many kinds
        reason = refusal(exc)
        if reason is not None:
            raise UnsafeWeightsError(
                f"{what}: {p} was refused ({reason}): it is not a plain YOLO checkpoint "
                "and could run code if unpickled; load only weights that `robograsp "
                "detector train` or Ultralytics wrote") from None
        raise ConfigError(f"{what}: {p}: not a YOLO checkpoint "
                          f"({type(exc).__name__}: {_first_line(exc)})") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else ""
