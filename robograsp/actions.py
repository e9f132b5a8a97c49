"""Action layouts: what each column of an action means (the contract between episodes,
policies, the twin's EE controller and the app's policy runner).

- `TOP_DOWN` `[x, y, z, gripper]`: the tool-site target in the base frame [m] with the
  wrist held top-down (`RobotSpec.tool_down`: fingers closing along base y), and the
  gripper command (0 open, 1 closed), held for one control period.
- `TOP_DOWN_YAW` `[x, y, z, yaw, gripper]`: the same with the wrist turned by `yaw` [rad]
  about the base z axis (the fingers then close along the base y axis turned by yaw), for
  tasks whose objects lie at any heading (`pick_cup_yaw`). Yaw is kept in [-pi/2, pi/2):
  a parallel gripper half a turn round grasps the same way (`geometry.wrap_half_turn`).

Each task names its layout (`TaskSpec.action_layout`); episodes store theirs
(`action_layout`), checkpoints the layout they were trained on, and `robograsp eval`
refuses a checkpoint whose layout is not its task's. `Action` is the one typed action the
episode loop executes; `Action.vector` / `Action.from_vector` are the only places that
know a layout's column order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robograsp.errors import ConfigError
from robograsp.geometry import FloatArray, quat_mul, quat_to_mat, yaw_quat

TOP_DOWN = ("x", "y", "z", "gripper")
TOP_DOWN_YAW = ("x", "y", "z", "yaw", "gripper")
LAYOUTS: dict[str, tuple[str, ...]] = {"top_down": TOP_DOWN, "top_down_yaw": TOP_DOWN_YAW}
ACTION_LAYOUT = TOP_DOWN  # the default layout: the paper's tasks (TaskSpec.action_layout)


GRIPPER_MODES = ("latch", "raw")


def check_layout(layout: Sequence[str], where: str) -> tuple[str, ...]:
    """`layout` as a tuple if it is one of LAYOUTS, else an error naming `where`."""
    out = tuple(layout)
    if out not in LAYOUTS.values():
        raise ConfigError(f"{where}: action layout {list(out)} is not one of "
                          f"{[list(v) for v in LAYOUTS.values()]}")
    return out


@dataclass(frozen=True)
class Action:
    """One control period's command: tool position (3,) [m, base frame], gripper (0 open ..
    1 closed) and wrist yaw [rad] about base z (0: top-down, the `TOP_DOWN` layout)."""

    position: FloatArray
    gripper: float
    yaw: float = 0.0

    def vector(self, layout: Sequence[str]) -> FloatArray:
        """The action as a row of `layout`; a `TOP_DOWN` row cannot carry a turned wrist."""
        layout = check_layout(layout, "Action.vector")
        if "yaw" not in layout and abs(self.yaw) > 1e-9:
            raise ConfigError(f"an action with yaw {self.yaw:.3f} rad cannot be written in "
                              f"the layout {list(layout)}")
        values = {"x": self.position[0], "y": self.position[1], "z": self.position[2],
                  "yaw": self.yaw, "gripper": self.gripper}
        return np.array([values[c] for c in layout], dtype=np.float64)

    @staticmethod
    def from_vector(layout: Sequence[str], row: Sequence[float]) -> "Action":
        """A row of `layout` (a policy's output, an episode's /action) as an Action; the
        gripper is clipped to [0, 1], as the gripper's command range."""
        layout = check_layout(layout, "Action.from_vector")
        row = np.asarray(row, dtype=np.float64).reshape(-1)
        if row.shape[0] != len(layout):
            raise ConfigError(f"an action row of {row.shape[0]} values for the layout "
                              f"{list(layout)}")
        col = {c: float(v) for c, v in zip(layout, row)}
        return Action(np.array([col["x"], col["y"], col["z"]]),
                      float(np.clip(col["gripper"], 0.0, 1.0)), col.get("yaw", 0.0))


YAW_LIMIT = np.pi / 2  # [rad] the wrist yaw an action may ask for (beyond: the same grasp)


def tool_orientation(tool_down: FloatArray, yaw: float) -> FloatArray:
    """The tool's target (wxyz): the robot's top-down grasp turned by `yaw` about base z."""
    return tool_down if yaw == 0.0 else quat_mul(yaw_quat(yaw), tool_down)


def wrist_yaw(tool_quat: FloatArray, tool_down: FloatArray) -> float:
    """How far [rad, in (-pi, pi]] a tool orientation is turned about base z from the
    top-down grasp: the inverse of `tool_orientation` for a tool that points down."""
    r = quat_to_mat(tool_quat) @ quat_to_mat(tool_down).T
    return float(np.arctan2(r[1, 0], r[0, 0]))


class GripperLatch:
    """A learnt gripper command made decisive: once it rises above `close_above` the
    fingers are commanded fully closed (1.0) until it falls below `open_below`; anything
    else passes through. A policy whose predicted closure wobbles around the grasp (0.6,
    0.9, 0.7 ...) then closes once instead of loosening and re-closing on every wobble,
    each of which the grasp monitor counts as an attempt. Pre-shaping commands (the expert
    never pre-shapes beyond half closed: robograsp/experts/scripted.py) stay below
    `open_below` and pass through, so the opening before a grasp is unchanged."""

    def __init__(self, close_above: float = 0.75, open_below: float = 0.5) -> None:
        if not 0.0 < open_below < close_above < 1.0:
            raise ValueError(f"gripper latch: need 0 < open_below ({open_below}) < "
                             f"close_above ({close_above}) < 1")
        self.close_above, self.open_below = close_above, open_below
        self.closed = False

    def reset(self) -> None:
        self.closed = False

    def __call__(self, command: float) -> float:
        if self.closed and command < self.open_below:
            self.closed = False
        elif not self.closed and command > self.close_above:
            self.closed = True
        return 1.0 if self.closed else float(command)
