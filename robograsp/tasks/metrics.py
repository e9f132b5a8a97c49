"""Task success (TSR) and grasp success (GSR), scored from the twin's ground truth.

TSR: the target rises LIFT_HEIGHT above its start and stays there for HOLD_TIME.
GSR: every gripper closure (command crossing CLOSE_THRESHOLD upwards) is an attempt; it
succeeds when, with the target lifted at least GRASP_LIFT above where it was at closure,
both pads touch the target and every pad contact lies on its grasp region (handle, wall or
body). GSR = successful attempts / attempts.
"""

from __future__ import annotations

import numpy as np

from robograsp.sim.twin import Twin
from robograsp.tasks.spec import HOLD_TIME, LIFT_HEIGHT

CLOSE_THRESHOLD = 0.5
GRASP_LIFT = 0.03  # [m]
REGION_MARGIN = 0.008  # [m] tolerance of "on the grasp region", about a pad's half thickness


class SuccessMonitor:
    """Latches success once the target has been held lifted for HOLD_TIME."""

    def __init__(self, twin: Twin, target: str) -> None:
        self.twin = twin
        self.target = target
        self.z0 = float(twin.object_pose(target).pos[2])
        self._lifted_since: float | None = None
        self.success = False

    def update(self) -> bool:
        lifted = float(self.twin.object_pose(self.target).pos[2]) - self.z0 >= LIFT_HEIGHT
        now = self.twin.time
        if not lifted:
            self._lifted_since = None
        elif self._lifted_since is None:
            self._lifted_since = now
        elif now - self._lifted_since >= HOLD_TIME - 1e-9:
            self.success = True
        return self.success


class GraspMonitor:
    """Counts grasp attempts and classifies each one."""

    def __init__(self, twin: Twin, target: str) -> None:
        self.twin = twin
        self.target = target
        self.region = twin.task.object(target).region
        self.attempts = 0
        self.successes = 0
        self._closed = False
        self._attempt_ok = False
        self._z_at_close = 0.0

    def update(self, gripper_command: float) -> None:
        closed = gripper_command >= CLOSE_THRESHOLD
        if closed and not self._closed:
            self.attempts += 1
            self._attempt_ok = False
            self._z_at_close = float(self.twin.object_pose(self.target).pos[2])
        elif not closed and self._closed:
            self._finish()
        self._closed = closed
        if closed and not self._attempt_ok:
            self._attempt_ok = self.holding_on_region(min_lift=GRASP_LIFT)

    def holding_on_region(self, min_lift: float) -> bool:
        """Both pads on the target's grasp region, target raised by `min_lift` [m]."""
        pose = self.twin.object_pose(self.target)
        if float(pose.pos[2]) - self._z_at_close < min_lift:
            return False
        left, right = self.twin.pad_contacts(self.target)
        if not left or not right:
            return False
        rot = pose.matrix()[:3, :3]
        points = np.array(left + right)
        local = (points - pose.pos) @ rot
        return all(self.region.contains(p, REGION_MARGIN) for p in local)

    def _finish(self) -> None:
        if self._attempt_ok:
            self.successes += 1
        self._attempt_ok = False

    def close(self) -> None:
        """End of episode: an attempt still closed counts with what it reached."""
        if self._closed:
            self._finish()
            self._closed = False

    @property
    def gsr(self) -> float:
        return self.successes / self.attempts if self.attempts else 0.0
