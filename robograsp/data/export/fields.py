"""The field mapping of every export format, in one place.

Each row names one of our per-step values, where it comes from in the episode file
(`robograsp.data.schema`), and what it is called in a LeRobotDataset v3 and in a robomimic
HDF5 file. `docs/datasets.md` shows the same table; `lerobot.py` and `robomimic.py` only
read it from here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from robograsp.data import schema

# Our ee_pose is x, y, z, qw, qx, qy, qz (schema.EE_POSE); robomimic / robosuite keep
# quaternions as x, y, z, w, so ee_quat is reordered there.
EE_POSE_NAMES = ("x", "y", "z", "qw", "qx", "qy", "qz")
STATE_NAMES = (*EE_POSE_NAMES, "gripper")
BOX_NAMES = tuple(schema.GRASP_BOX_FIELDS)

# LeRobot's fixed per-frame columns (lerobot.datasets.utils.DEFAULT_FEATURES).
LEROBOT_DEFAULT_FEATURES: dict[str, dict[str, object]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}


@dataclass(frozen=True)
class Field:
    """One exported per-step vector: `ours` describes the source, `lerobot` and
    `robomimic` are the names in each format (robomimic keys under `obs/` unless they are
    top-level like `actions`)."""

    ours: str
    lerobot: str
    robomimic: tuple[str, ...]
    doc: str


FIELDS: tuple[Field, ...] = (
    Field(f"{schema.EE_POSE} + {schema.GRIPPER}", "observation.state",
          ("obs/ee_pos", "obs/ee_quat", "obs/gripper"),
          "ee pose x, y, z, qw, qx, qy, qz and gripper opening; robomimic ee_quat is x, y, z, w"),
    Field(schema.ACTION, "action", ("actions",), "commanded action, names = action_layout"),
    Field(schema.GRASP_BOX, "observation.grasp_box", ("obs/grasp_box",),
          "the target's grasp box, names = GRASP_BOX_FIELDS"),
    Field(schema.GRASP_BOX_PRED, "observation.grasp_box_pred", ("obs/grasp_box_pred",),
          "the detector's box; all zeros (no box) in episodes without one"),
    Field("attr prompt_box", "observation.prompt_box", ("obs/prompt_box",),
          "prompted tasks only: the prompt box repeated per step"),
    Field(f"{schema.IMAGES}/<camera>", "observation.images.<camera>", ("obs/<camera>_image",),
          "RGB frames: an H.264 (or AV1) video in LeRobot, uint8 (T, H, W, 3) in robomimic"),
)


def task_string(task: str, target: str) -> str:
    """The natural-language task of an episode, e.g. 'pick_big: pick up the big_block'."""
    return f"{task}: pick up the {target}"


def camera_key(camera: str) -> str:
    return f"observation.images.{camera}"


def robomimic_image_key(camera: str) -> str:
    return f"{camera}_image"


def state(ee_pose: np.ndarray, gripper: np.ndarray) -> np.ndarray:
    """(T, 8): ee pose (T, 7) then gripper (T, 1)."""
    return np.concatenate([ee_pose, gripper.reshape(len(gripper), 1)], axis=1)


def quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


_TASK_STRING = re.compile(r"^([A-Za-z0-9][A-Za-z0-9_.-]*): pick up the (\S.*)$")


def parse_task_string(text: str) -> tuple[str, str] | None:
    """(task, target) of a `task_string`, or None for any other text (import)."""
    m = _TASK_STRING.match(text.strip())
    return (m.group(1), m.group(2).strip()) if m else None
