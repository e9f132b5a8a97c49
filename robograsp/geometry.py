"""Small rigid-body helpers. Quaternions are (w, x, y, z), as in MuJoCo and mink."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Pose:
    """A frame's pose in the robot base frame: position [m] and unit quaternion (w, x, y, z)."""

    pos: FloatArray
    quat: FloatArray

    @staticmethod
    def make(pos: ArrayLike, quat: ArrayLike = (1.0, 0.0, 0.0, 0.0)) -> "Pose":
        q = np.asarray(quat, dtype=np.float64)
        return Pose(np.asarray(pos, dtype=np.float64).copy(), q / np.linalg.norm(q))

    def as_array(self) -> FloatArray:
        """(7,) x, y, z, qw, qx, qy, qz: the layout of /observations/ee_pose."""
        return np.concatenate([self.pos, self.quat])

    def matrix(self) -> FloatArray:
        """(4, 4) homogeneous transform."""
        out = np.eye(4)
        out[:3, :3] = quat_to_mat(self.quat)
        out[:3, 3] = self.pos
        return out


def quat_to_mat(quat: ArrayLike) -> FloatArray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=np.float64))
    return mat.reshape(3, 3)


def mat_to_quat(mat: ArrayLike) -> FloatArray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, dtype=np.float64).reshape(9))
    return quat


def look_at_quat(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> FloatArray:
    """Orientation of a MuJoCo camera at `eye` looking at `target` (cameras look along -z)."""
    eye_v, target_v, up_v = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    back = eye_v - target_v
    back /= np.linalg.norm(back)
    right = np.cross(up_v, back)
    right /= np.linalg.norm(right)
    cam_up = np.cross(back, right)
    return mat_to_quat(np.stack([right, cam_up, back], axis=1))


def rotation_angle(q_a: ArrayLike, q_b: ArrayLike) -> float:
    """Angle [rad] of the rotation between two unit quaternions."""
    dot = abs(float(np.dot(np.asarray(q_a, dtype=np.float64), np.asarray(q_b, dtype=np.float64))))
    return 2.0 * float(np.arccos(min(dot, 1.0)))


def yaw_quat(yaw: float) -> FloatArray:
    """(w, x, y, z) of a rotation by `yaw` [rad] about the base z axis."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def quat_mul(q_a: ArrayLike, q_b: ArrayLike) -> FloatArray:
    """The rotation q_a applied after q_b."""
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(q_a, dtype=np.float64), np.asarray(q_b, dtype=np.float64))
    return out


def yaw_of(quat: ArrayLike) -> float:
    """Heading [rad] about base z of a frame's x axis (for a frame that stands upright)."""
    x_axis = quat_to_mat(quat)[:, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))


def wrap_half_turn(angle: float) -> float:
    """`angle` [rad] modulo pi, in [-pi/2, pi/2): a parallel gripper turned by half a turn
    grasps the same way, so a wrist yaw means the same at a and a + pi."""
    return float((angle + np.pi / 2) % np.pi - np.pi / 2)
