"""Scripted experts: solve any task target from ground-truth object poses.

The plan is a handful of waypoints around the target's grasp region (above, descend,
close, lift, hold) with small seeded perturbations of the grasp point, heights and speed,
so demonstrations vary the way a human operator's do. The expert emits one action per
control step: the tool position target and the gripper command.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robograsp.geometry import FloatArray
from robograsp.sim.twin import Twin
from robograsp.tasks.objects import ObjectSpec

FINGER_CLEARANCE = 0.022  # [m] lowest tool height that keeps fingertips off the table


@dataclass(frozen=True)
class Waypoint:
    position: tuple[float, float, float]
    gripper: float
    dwell: float  # [s] to wait at the waypoint once reached


def grasp_point(obj: ObjectSpec, origin: FloatArray) -> FloatArray:
    """Tool target [m, base frame] at the centre of an (unrotated) object's grasp region."""
    c = np.asarray(obj.region.center)
    z = float(np.clip(c[2], FINGER_CLEARANCE, max(obj.height - 0.012, FINGER_CLEARANCE)))
    return np.array([origin[0] + c[0], origin[1] + c[1], origin[2] + z])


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
        g = grasp_point(obj, twin.object_pose(target).pos)
        g += rng.uniform([-0.002, -0.002, -0.003], [0.002, 0.002, 0.003])
        g[2] = max(g[2], FINGER_CLEARANCE)
        pre = pre_grasp_command(obj, twin.robot.gripper.max_opening)
        approach = g + np.array([0.0, 0.0, obj.height + rng.uniform(0.06, 0.10)])
        approach[2] = max(approach[2], g[2] + 0.08)
        lift = g + np.array([0.0, 0.0, 0.10 + rng.uniform(0.06, 0.09)])
        self.speed = float(rng.uniform(0.22, 0.32))  # [m/s] tool speed between waypoints
        self.waypoints = [
            Waypoint(tuple(approach), pre, float(rng.uniform(0.1, 0.3))),
            Waypoint(tuple(g), pre, float(rng.uniform(0.2, 0.4))),
            Waypoint(tuple(g), 1.0, float(rng.uniform(0.6, 0.8))),
            Waypoint(tuple(lift), 1.0, 10.0),
        ]
        self._target = np.asarray(start, dtype=np.float64).copy()
        self._gripper = 0.0
        self._index = 0
        self._dwell_left = self.waypoints[0].dwell

    def act(self, dt: float) -> tuple[FloatArray, float]:
        """Next (tool position (3,), gripper command) for a control period of dt [s]."""
        wp = self.waypoints[self._index]
        goal = np.asarray(wp.position)
        delta = goal - self._target
        dist = float(np.linalg.norm(delta))
        step = self.speed * dt
        # The gripper moves only once the tool has arrived, as an operator would.
        if dist > step:
            self._target = self._target + delta / dist * step
        else:
            self._target = goal.copy()
            self._gripper = wp.gripper
            self._dwell_left -= dt
            if self._dwell_left <= 0 and self._index < len(self.waypoints) - 1:
                self._index += 1
                self._dwell_left = self.waypoints[self._index].dwell
        return self._target.copy(), self._gripper
