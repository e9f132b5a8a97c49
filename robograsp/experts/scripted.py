"""Scripted experts: solve any task target from ground-truth object poses.

The plan is a handful of waypoints around the target's grasp region (above, descend,
close, lift, hold) with small seeded perturbations of the grasp point, heights and speed,
so demonstrations vary the way a human operator's do. The expert emits one action per
control step (`Action`): the tool position target, the wrist yaw and the gripper command.
In a task whose layout has the wrist yaw, the wrist turns to the target's heading (the
fingers then close across a turned mug's handle as across an unturned one); it turns at a
bounded rate while the tool travels to the first waypoint, as an operator's hand would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robograsp.actions import Action
from robograsp.geometry import FloatArray, wrap_half_turn, yaw_of
from robograsp.sim.twin import Twin
from robograsp.tasks.objects import ObjectSpec

FINGER_CLEARANCE = 0.022  # [m] lowest tool height that keeps fingertips off the table
YAW_SPEED = 2.0  # [rad/s] how fast the expert turns the wrist (a half turn in ~1.6 s)


@dataclass(frozen=True)
class Waypoint:
    position: tuple[float, float, float]
    gripper: float
    dwell: float  # [s] to wait at the waypoint once reached
    yaw: float = 0.0  # [rad] wrist yaw held at this waypoint


def grasp_point(obj: ObjectSpec, origin: FloatArray, heading: float = 0.0) -> FloatArray:
    """Tool target [m, base frame] at the centre of an object's grasp region, the object
    standing at `origin` turned by `heading` [rad] about z."""
    c = np.array(obj.region.center, dtype=np.float64)
    c[2] = float(np.clip(c[2], FINGER_CLEARANCE, max(obj.height - 0.012, FINGER_CLEARANCE)))
    cos, sin = np.cos(heading), np.sin(heading)
    return np.asarray(origin, dtype=np.float64) + np.array(
        [cos * c[0] - sin * c[1], sin * c[0] + cos * c[1], c[2]])


def heading(twin: Twin, target: str) -> float:
    """The target's heading [rad] about z, in a task whose actions carry the wrist yaw;
    0 in the others (their objects stand unturned, and the plan ignores a settled tilt)."""
    if "yaw" not in twin.task.action_layout:
        return 0.0
    return yaw_of(twin.object_pose(target).quat)


def pre_grasp_command(obj: ObjectSpec, max_opening: float) -> float:
    """Gripper command that opens the pads to the grasp width plus a margin.

    Never more than half closed, so the pads stay clear of the object on the way down
    (pre-shaping touches nothing, so it is no grasp attempt: robograsp/tasks/metrics.py).
    """
    margin = 0.035 if obj.strategy == "diameter" else 0.03
    opening = min(max(obj.grasp_width + margin, 0.55 * max_opening), max_opening)
    return float(np.clip(1.0 - opening / max_opening, 0.0, 1.0))


class ScriptedExpert:
    """Plans once at construction from the twin's ground truth; `act` is called per step."""

    def __init__(self, twin: Twin, target: str, rng: np.random.Generator,
                 start: FloatArray, grasp: ObjectSpec | None = None) -> None:
        """Plan from the twin's ground truth, starting at tool position `start` (3,) [m].

        grasp: plan for this object spec's grasp region and width instead of the target's
            own (placed at the target's pose) - how tests script a wrong-part grasp.
        """
        obj = grasp or twin.task.object(target)
        turn = heading(twin, target)
        g = grasp_point(obj, twin.object_pose(target).pos, turn)
        yaw = wrap_half_turn(turn)  # the fingers close the same way half a turn round
        g += rng.uniform([-0.002, -0.002, -0.003], [0.002, 0.002, 0.003])
        g[2] = max(g[2], FINGER_CLEARANCE)
        pre = pre_grasp_command(obj, twin.robot.gripper.max_opening)
        approach = g + np.array([0.0, 0.0, obj.height + rng.uniform(0.06, 0.10)])
        approach[2] = max(approach[2], g[2] + 0.08)
        lift = g + np.array([0.0, 0.0, 0.10 + rng.uniform(0.06, 0.09)])
        self.speed = float(rng.uniform(0.22, 0.32))  # [m/s] tool speed between waypoints
        self.waypoints = [
            Waypoint(tuple(approach), pre, float(rng.uniform(0.1, 0.3)), yaw),
            Waypoint(tuple(g), pre, float(rng.uniform(0.2, 0.4)), yaw),
            Waypoint(tuple(g), 1.0, float(rng.uniform(0.6, 0.8)), yaw),
            Waypoint(tuple(lift), 1.0, 10.0, yaw),
        ]
        self._target = np.asarray(start, dtype=np.float64).copy()
        self._yaw = 0.0  # the episode starts with the wrist top-down
        self._gripper = 0.0
        self._index = 0
        self._dwell_left = self.waypoints[0].dwell

    def act(self, dt: float) -> Action:
        """The next action for a control period of dt [s]."""
        wp = self.waypoints[self._index]
        goal = np.asarray(wp.position)
        delta = goal - self._target
        dist = float(np.linalg.norm(delta))
        step = self.speed * dt
        turn = wp.yaw - self._yaw
        turned = abs(turn) <= YAW_SPEED * dt
        self._yaw = wp.yaw if turned else self._yaw + float(np.sign(turn)) * YAW_SPEED * dt
        # The gripper moves only once the tool has arrived (and the wrist turned), as an
        # operator would.
        if dist > step:
            self._target = self._target + delta / dist * step
        elif not turned:
            self._target = goal.copy()
        else:
            self._target = goal.copy()
            self._gripper = wp.gripper
            self._dwell_left -= dt
            if self._dwell_left <= 0 and self._index < len(self.waypoints) - 1:
                self._index += 1
                self._dwell_left = self.waypoints[self._index].dwell
        return Action(self._target.copy(), self._gripper, self._yaw)
