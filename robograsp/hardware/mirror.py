"""A twin that follows an arm it does not simulate: the measured joints and gripper set into
the task scene, forward kinematics only. It gives the tool pose of any arm, and the
dashboard's 3D view and the episode metadata a scene to read."""

from __future__ import annotations

import threading

import mujoco
import numpy as np

from robograsp.geometry import FloatArray
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.twin import Twin


class ArmMirror:
    def __init__(self, spec: RobotSpec, twin: Twin) -> None:
        self.spec = spec
        self.lock = threading.RLock()  # guards the twin (shared with the cameras)
        self.twin = twin
        m = twin.model
        self._arm_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in spec.arm_joints])
        self._grip_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in spec.gripper.joints])

    def follow(self, q: FloatArray, gripper: float) -> None:
        """Set the measured arm into the scene (short: called on the readers' threads)."""
        g = self.spec.gripper
        with self.lock:
            self.twin.data.qpos[self._arm_qadr] = q
            self.twin.data.qpos[self._grip_qadr] = (
                g.joint_open + gripper * (g.joint_closed - g.joint_open))
            mujoco.mj_kinematics(self.twin.model, self.twin.data)

    def follow_scene(self, qpos: FloatArray) -> bool:
        """The whole scene (a simulated arm's SimWorld); False if it is another model's."""
        with self.lock:
            if qpos.shape != (self.twin.model.nq,):
                return False
            self.twin.data.qpos[:] = qpos
            mujoco.mj_forward(self.twin.model, self.twin.data)
            return True
