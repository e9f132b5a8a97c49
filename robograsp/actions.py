"""Action layouts: what each column of an action means (the contract between episodes,
policies, the twin's EE controller and the app's policy runner).

`TOP_DOWN` is the only layout so far: the tool-site target in the base frame [m] with the
wrist held top-down (`RobotSpec.tool_down`), and the gripper command (0 open, 1 closed),
held for one control period. Episodes store their layout (`action_layout`), checkpoints
the layout they were trained on, and `robograsp eval` refuses a checkpoint whose layout
the twin does not execute.
"""

from __future__ import annotations

TOP_DOWN = ("x", "y", "z", "gripper")
ACTION_LAYOUT = TOP_DOWN  # what collection and teleop record, and the twin executes


GRIPPER = TOP_DOWN.index("gripper")
GRIPPER_MODES = ("latch", "raw")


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
