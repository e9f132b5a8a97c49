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
