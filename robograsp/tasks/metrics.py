"""Task success (TSR) and grasp success (GSR), scored from the twin's ground truth.

TSR: the target rises LIFT_HEIGHT above its start and stays there for HOLD_TIME.

GSR, as the RoboGrasp paper means it: one grasp attempt is one closure of the gripper
measured at the fingers, never a command crossing a threshold. An attempt starts when the
fingers have closed onto something (both pads touch the same object, whichever it is) or
closed (almost) fully on nothing (AIR_CLOSED); pre-shaping the fingers during the approach
touches nothing and stays far below AIR_CLOSED, so it is not an attempt. The attempt ends
when the measured closure falls OPEN_MARGIN below its settled peak (the fingers opened) or
at episode end. It succeeds when, during it, both pads held the target on its grasp region
(handle, wall or body) with the target lifted at least GRASP_LIFT above its height at the
start of the attempt, and the target was not dropped afterwards (both-pad contact lost while
the fingers stayed closed). A grasp on the wrong object or the wrong part is a failed
attempt. GSR = successful attempts / attempts, pooled over attempts.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from robograsp.sim.twin import Twin
from robograsp.tasks.spec import HOLD_TIME, LIFT_HEIGHT

GRASP_LIFT = 0.03  # [m]
REGION_MARGIN = 0.008  # [m] tolerance of "on the grasp region", about a pad's half thickness

# Closure thresholds, measured on the rg6 twin (closure 0 open .. 1 closed; 0.01 of closure is
# about 1 mm of pad travel, max opening 0.104 m):
# - closed on air with command 1: 1.000 (0.905 after 50 ms, 0.99 after 90 ms); a command c
#   on air settles at closure c, so a command chattering around 0.5 stays near 0.45-0.55.
# - scripted pre-grasp (pre_grasp_command): 0.00-0.45 (0.45 for mugs and the wall cup).
# - holding, settled: big_block 0.443, tissue_pack 0.225, chocolate_bar 0.424, biscuit_pack
#   0.383, mnm_box 0.593, red_paper_cup 0.322, blue_plastic_cup_fewshot 0.38-0.49,
#   mug handles 0.920, blue_plastic_cup wall 0.984.
# - at impact the fingers overshoot for 20-30 ms: up to 0.06 above the settled hold
#   (big_block 0.49 -> 0.443); opening on release falls 0.14 in the first 10 ms.
# - both-pad contact flickers off for up to 4 ticks (40 ms) during a good hold (cups, mugs).
# With these values the scripted expert scores exactly 1 attempt / 1 success on all 69
# (target, placement, seed) picks swept, whether update runs at 100 Hz or 10 Hz.
AIR_CLOSED = 0.9  # closure that starts an attempt without contact: only a command >= 0.9 on air
OPEN_MARGIN = 0.05  # fall below the settled peak that ends an attempt (about 5 mm of pads);
#                     also the closing needed before the next attempt can start
SETTLE_TIME = 0.03  # [s] the peak uses the minimum over this window (and at least 2 samples),
#                     ignoring the impact overshoot
DROP_WINDOW = 0.1  # [s] contact loss with the fingers still closed this long is a drop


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
    """Counts grasp attempts from the measured finger closure and contacts, and scores each.

    A state machine on the twin's ground truth, fed once per IK tick by `update`:

    - idle -> attempt: the fingers have closed again since the last attempt (closure risen
      by at least OPEN_MARGIN above its lowest value since then) and either both pads touch
      the same object (any object: the target, another one) or the closure reached
      AIR_CLOSED (closed on nothing).
    - attempt -> idle: the measured closure falls OPEN_MARGIN below the attempt's settled
      peak (the fingers opened), or `close()` at episode end.
    - success: at some tick of the attempt `holding_on_region(GRASP_LIFT)` held, and the
      target was not dropped: once both pads touched the target, losing that contact for
      longer than DROP_WINDOW without the fingers opening (or until the episode ended)
      fails the attempt. Contact lost because the fingers opened is a release, not a drop.
    """

    def __init__(self, twin: Twin, target: str) -> None:
        self.twin = twin
        self.target = target
        self.region = twin.task.object(target).region
        self.attempts = 0
        self.successes = 0
        self._in_attempt = False
        self._attempt_ok = False
        self._z_at_close = 0.0  # target height at the start of the current attempt [m]
        closure = twin.gripper_closure()
        self._low = closure  # lowest closure since the last attempt ended (or the start)
        self._recent: deque[tuple[float, float]] = deque()  # (time, closure) over SETTLE_TIME
        self._peak = 0.0  # settled peak closure of the current attempt
        self._held_target = False  # both pads touched the target during this attempt
        self._lost_at: float | None = None  # when that contact was lost, fingers still closed
        self._dropped = False

    def update(self, gripper_command: float | None = None) -> None:
        """Advance by one tick. The command is ignored: attempts are counted from the measured
        closure and contacts only, so a chattering command cannot inflate them."""
        now = self.twin.time
        closure = self.twin.gripper_closure()
        self._recent.append((now, closure))
        # At least the previous sample too, so that callers ticking slower than the
        # overshoot lasts (the teleop app scores per camera frame) still skip it.
        while len(self._recent) > 2 and now - self._recent[0][0] > SETTLE_TIME + 1e-9:
            self._recent.popleft()
        settled = min(c for _, c in self._recent)

        if self._in_attempt:
            self._peak = max(self._peak, settled)
            if closure < self._peak - OPEN_MARGIN:
                self._finish()  # the fingers opened: a contact loss just before is a release
                self._low = closure
            else:
                self._track_target()
        else:
            self._low = min(self._low, closure)
            closed_again = closure >= self._low + OPEN_MARGIN
            if closed_again and (closure >= AIR_CLOSED or self._pads_on_one_object()):
                self._start(settled)
        if self._in_attempt and not self._attempt_ok:
            self._attempt_ok = self.holding_on_region(min_lift=GRASP_LIFT)

    def holding_on_region(self, min_lift: float) -> bool:
        """Both pads on the target's grasp region, target raised by `min_lift` [m] above its
        height at the start of the current attempt."""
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

    def _pads_on_one_object(self) -> bool:
        return any(all(self.twin.pad_contacts(name)) for name in self.twin.objects)

    def _start(self, settled: float) -> None:
        self.attempts += 1
        self._in_attempt = True
        self._attempt_ok = False
        self._z_at_close = float(self.twin.object_pose(self.target).pos[2])
        self._peak = settled
        self._held_target = False
        self._lost_at = None
        self._dropped = False
        self._track_target()

    def _track_target(self) -> None:
        """Drop detection: both-pad contact with the target lost while the fingers stay closed."""
        if self._dropped:
            return
        if all(self.twin.pad_contacts(self.target)):
            self._held_target = True
            self._lost_at = None
        elif self._held_target:
            if self._lost_at is None:
                self._lost_at = self.twin.time
            elif self.twin.time - self._lost_at >= DROP_WINDOW - 1e-9:
                self._dropped = True

    def _finish(self) -> None:
        if self._attempt_ok and not self._dropped:
            self.successes += 1
        self._in_attempt = False
        self._attempt_ok = False

    def close(self) -> None:
        """End of episode: an attempt still under way counts with what it reached; a target
        lost while the fingers were still closed counts as dropped."""
        if self._in_attempt:
            if self._lost_at is not None:
                self._dropped = True
            self._finish()

    @property
    def gsr(self) -> float:
        return self.successes / self.attempts if self.attempts else 0.0
