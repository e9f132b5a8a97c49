"""Ultralytics, strictly offline: no hub, no telemetry, no downloads (fonts, weights, data).

Import Ultralytics through `ultralytics_yolo()` only: the offline switches are read when
the package is first imported.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

CONFIG_DIR = Path.home() / ".config" / "robograsp" / "ultralytics"


def ultralytics_yolo() -> Any:
    """The `YOLO` class, with Ultralytics configured never to touch the network."""
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_CONFIG_DIR", str(CONFIG_DIR))
    os.environ.setdefault("YOLO_VERBOSE", "False")
    CONFIG_DIR.mkdir(parents=True, exist_ok=True)
    from ultralytics import YOLO, settings

    # Only keys this Ultralytics version knows (settings.update rejects unknown ones).
    wanted = {"sync": False, "wandb": False, "mlflow": False, "tensorboard": False,
              "clearml": False, "comet": False, "dvc": False, "neptune": False,
              "raytune": False, "vscode_msg": False, "openvino_msg": False}
    settings.update({k: v for k, v in wanted.items() if k in settings})
    return YOLO
