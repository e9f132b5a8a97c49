"""End-effector target -> IK -> joint targets on the twin, for one control period.

Actions (from an expert, a policy or a replay; `robograsp.actions.Action`) are held for one
control period, during which the IK runs at `ik_hz` and the physics at the twin's rate. Expert data and policy
rollouts go through this same path, so an action means the same thing in both.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from robograsp.actions import Action, tool_orientation
from robograsp.control.ik import IKController
from robograsp.geometry import FloatArray, Pose
from robograsp.sim.twin import Twin


class EEController:
    """Drives a twin's tool to held targets through the shared IK controller."""

    def __init__(self, twin: Twin, ik: IKController, ik_hz: float = 100.0,
                 orientation: FloatArray | None = None) -> None:
        """orientation: the tool's target (wxyz) at yaw 0; default the robot's top-down
        grasp (`RobotSpec.tool_down`: approach straight down, fingers closing along base
        y). An action's yaw turns it about base z."""
        self.twin = twin
        self.ik = ik
        self.ik_dt = 1.0 / ik_hz
        self.orientation = np.asarray(twin.robot.tool_down if orientation is None
                                      else orientation, dtype=np.float64)
        self.ik.reset(twin.arm_qpos())

    def run(self, action: Action, duration: float,
            on_tick: Callable[[float], None] | None = None) -> None:
        """Track an action (tool position, wrist yaw, gripper) for `duration` [s].

        `on_tick(gripper)` runs after every IK tick, for monitors that watch contacts.
        """
        gripper = action.gripper
        target = Pose.make(action.position, tool_orientation(self.orientation, action.yaw))
        n = max(1, int(round(duration / self.ik_dt)))
        for _ in range(n):
            q = self.ik.step(target, self.ik_dt)
            self.twin.command(q, gripper)
            self.twin.step(self.ik_dt)
            if on_tick is not None:
                on_tick(gripper)
