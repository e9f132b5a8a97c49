"""From controller poses in the headset's frame to end-effector targets in the robot's.

Calibration rotates the XR reference space (y up, -z forward) into the robot base frame
(z up, x forward) so that "forward" for the operator is the direction they faced when they
calibrated. The clutch makes motion relative: while engaged, the target moves by the
controller's displacement since engagement (times `scale`); released, the target holds;
re-engaging re-anchors, so the operator can reposition their hand freely.

In a task whose actions carry the wrist yaw (`[x, y, z, yaw, gripper]`), rolling the
controller about its own forward axis turns the wrist: the controller's forward stands for
the gripper's approach axis (pointing down), so a roll by theta since engagement turns the
tool by theta about its approach, i.e. by -theta about base z, with the wrist kept top-down
and within the actions' yaw range. Only the roll counts: pointing the controller elsewhere
(pitch, heading) turns nothing, so an operator's hand can wander without tilting the tool.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robograsp.actions import YAW_LIMIT, tool_orientation, wrist_yaw
from robograsp.geometry import FloatArray, Pose, mat_to_quat, quat_to_mat

# The controller's forward axis in its own frame (WebXR grip / target-ray space: -z).
CONTROLLER_FORWARD = np.array([0.0, 0.0, -1.0])

# XR local-floor axes expressed in the robot base frame, for an operator who faces the
# robot's +x: XR -z (forward) -> base +x, XR x (right) -> base -y, XR y (up) -> base +z.
XR_TO_BASE = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass
class Calibration:
    """Rotation from the XR reference space to the robot base frame."""

    rotation: FloatArray

    @staticmethod
    def default() -> "Calibration":
        return Calibration(XR_TO_BASE.copy())

    @staticmethod
    def from_head(head_quat_wxyz: FloatArray) -> "Calibration":
        """Calibrate so that the direction the head faces (level) becomes the base +x."""
        forward_xr = quat_to_mat(head_quat_wxyz) @ np.array([0.0, 0.0, -1.0])
        yaw = np.arctan2(-forward_xr[0], -forward_xr[2])  # rotation of forward about XR +y
        c, s = np.cos(-yaw), np.sin(-yaw)
        undo_yaw = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        return Calibration(XR_TO_BASE @ undo_yaw)

    def vector(self, v_xr: FloatArray) -> FloatArray:
        return self.rotation @ np.asarray(v_xr, dtype=np.float64)

    def rotation_matrix(self, quat_xr: FloatArray) -> FloatArray:
        """(3, 3) base-frame rotation of an XR orientation given as (w, x, y, z)."""
        return self.rotation @ quat_to_mat(quat_xr)


class Clutch:
    """Relative teleoperation: displacement of the hand -> displacement of the target.

    scale: motion scale (1.0 = 1:1).
    follow_rotation: also apply the hand's rotation since engagement; off by default
        because the default action layout holds the wrist top-down.
    turn_wrist: the tool's top-down orientation (wxyz) when the controller's roll turns the
        wrist (see the module doc); None holds the orientation the clutch engaged with.
    """

    def __init__(self, scale: float = 1.0, follow_rotation: bool = False,
                 turn_wrist: FloatArray | None = None) -> None:
        self.scale = scale
        self.follow_rotation = follow_rotation
        self.turn_wrist = None if turn_wrist is None else np.asarray(turn_wrist, dtype=np.float64)
        self.engaged = False
        self._hand0: FloatArray | None = None
        self._hand_rot0: FloatArray | None = None
        self._target0: Pose | None = None

    def engage(self, hand_pos_base: FloatArray, hand_rot_base: FloatArray, target: Pose) -> None:
        """Anchor: the current hand pose maps to the current target."""
        self.engaged = True
        self._hand0 = np.asarray(hand_pos_base, dtype=np.float64).copy()
        self._hand_rot0 = np.asarray(hand_rot_base, dtype=np.float64).copy()
        self._target0 = target

    def release(self) -> None:
        self.engaged = False
        self._hand0 = self._hand_rot0 = self._target0 = None

    def target(self, hand_pos_base: FloatArray, hand_rot_base: FloatArray) -> Pose | None:
        """The target for the current hand pose, or None when not engaged (hold)."""
        if not self.engaged or self._hand0 is None or self._target0 is None:
            return None
        pos = self._target0.pos + self.scale * (np.asarray(hand_pos_base) - self._hand0)
        quat = self._target0.quat
        if self.follow_rotation and self._hand_rot0 is not None:
            delta = np.asarray(hand_rot_base) @ self._hand_rot0.T
            quat = mat_to_quat(delta @ quat_to_mat(self._target0.quat))
        elif self.turn_wrist is not None and self._hand_rot0 is not None:
            roll = roll_since(self._hand_rot0, np.asarray(hand_rot_base))
            yaw0 = wrist_yaw(self._target0.quat, self.turn_wrist)
            yaw = float(np.clip(yaw0 - roll, -YAW_LIMIT, YAW_LIMIT))
            quat = tool_orientation(self.turn_wrist, yaw)
        return Pose.make(pos, quat)


def roll_since(rot0: FloatArray, rot: FloatArray) -> float:
    """The controller's roll [rad, in (-pi, pi]] from orientation rot0 to rot (both (3, 3),
    in any one frame): the twist of the relative rotation about the controller's forward
    axis (right-handed about forward: clockwise as the operator sees it from behind)."""
    q = mat_to_quat(rot0.T @ rot)  # the relative rotation, in the controller's own frame
    twist = 2.0 * np.arctan2(float(np.dot(q[1:], CONTROLLER_FORWARD)), float(q[0]))
    return float((twist + np.pi) % (2 * np.pi) - np.pi)
