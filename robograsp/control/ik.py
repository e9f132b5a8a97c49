"""Differential IK on mink: end-effector pose target -> arm joint targets.

The one IK controller of the project: the teleop app, the scripted experts and the policy
runner all turn end-effector targets into joint targets through it. It runs on the robot's
own MJCF (not the task scene), so it works the same against the twin and a real arm.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from robograsp.errors import ConfigError, IKError
from robograsp.geometry import FloatArray, Pose
from robograsp.sim.robot_spec import RobotSpec


@dataclass(frozen=True)
class IKConfig:
    """Weights and solver settings.

    position_cost: FrameTask weight on the tool position [1/m].
    orientation_cost: FrameTask weight on the tool orientation [1/rad]; the default grasp keeps
        the wrist orientation fixed, so this is not small.
    posture_cost: pull towards the home configuration, which resolves redundancy.
    damping: Levenberg-Marquardt damping of the QP.
    """

    position_cost: float = 1.0
    orientation_cost: float = 0.5
    posture_cost: float = 1e-3
    damping: float = 1e-4
    solver: str = "daqp"

    def __post_init__(self) -> None:
        for name in ("position_cost", "orientation_cost", "posture_cost", "damping"):
            if getattr(self, name) < 0:
                raise ConfigError(f"IKConfig.{name} must be >= 0, got {getattr(self, name)}")


class IKController:
    """Tracks an end-effector target with joint-limit and joint-velocity constraints.

    The controller owns the *commanded* arm configuration: each `step` moves it towards the
    target by at most the joint velocity limits times dt, so the joint targets it emits are
    always reachable in one control period.
    """

    def __init__(self, spec: RobotSpec, config: IKConfig | None = None) -> None:
        self.spec = spec
        self.config = config or IKConfig()
        self.model = mujoco.MjModel.from_xml_path(str(spec.mjcf))
        self._qadr = np.array(
            [self.model.jnt_qposadr[self.model.joint(j).id] for j in spec.arm_joints]
        )
        self.configuration = mink.Configuration(self.model)
        self._frame = mink.FrameTask(
            frame_name=spec.ee_site,
            frame_type="site",
            position_cost=self.config.position_cost,
            orientation_cost=self.config.orientation_cost,
            lm_damping=1.0,
        )
        self._posture = mink.PostureTask(self.model, cost=self.config.posture_cost)
        self._limits: list[mink.Limit] = [
            mink.ConfigurationLimit(self.model),
            mink.VelocityLimit(self.model, dict(zip(spec.arm_joints, spec.velocity_limits))),
        ]
        home = self.model.qpos0.copy()
        home[self._qadr] = spec.home_qpos
        self._home = home
        self.reset(np.asarray(spec.home_qpos))

    @property
    def q(self) -> FloatArray:
        """(N,) commanded arm joint positions."""
        return self.configuration.q[self._qadr].copy()

    def reset(self, q_arm: FloatArray) -> None:
        """Re-seed the commanded configuration, e.g. from measured joint positions."""
        q = self._home.copy()
        q[self._qadr] = q_arm
        self.configuration.update(q)
        self._posture.set_target(self._home)

    def fk(self, q_arm: FloatArray | None = None) -> Pose:
        """Tool-site pose for `q_arm` (default: the commanded configuration)."""
        if q_arm is not None:
            q = self.configuration.q.copy()
            q[self._qadr] = q_arm
            data = mujoco.MjData(self.model)
            data.qpos[:] = q
            mujoco.mj_kinematics(self.model, data)
            site = data.site(self.spec.ee_site)
            return Pose.make(site.xpos, _mat_quat(site.xmat))
        transform = self.configuration.get_transform_frame_to_world(self.spec.ee_site, "site")
        return Pose.make(transform.translation(), transform.rotation().wxyz)

    def step(self, target: Pose, dt: float) -> FloatArray:
        """One IK step of duration dt [s] towards `target`; returns the new (N,) joint targets."""
        if dt <= 0:
            raise ConfigError(f"IK step dt must be > 0, got {dt}")
        self._frame.set_target(
            mink.SE3.from_rotation_and_translation(mink.SO3(target.quat), target.pos)
        )
        try:
            velocity = mink.solve_ik(
                self.configuration,
                [self._frame, self._posture],
                dt,
                solver=self.config.solver,
                damping=self.config.damping,
                limits=self._limits,
            )
        except mink.NoSolutionFound as exc:
            raise IKError(f"IK QP ({self.config.solver}) found no solution: {exc}") from exc
        self.configuration.integrate_inplace(velocity, dt)
        return self.q

    def solve(self, target: Pose, dt: float = 0.01, max_steps: int = 500,
              tol: float = 1e-4) -> FloatArray:
        """Iterate `step` until the tool is within `tol` [m] of the target position."""
        for _ in range(max_steps):
            self.step(target, dt)
            if self.position_error(target) < tol:
                break
        return self.q

    def position_error(self, target: Pose) -> float:
        """Distance [m] from the commanded tool position to the target position."""
        return float(np.linalg.norm(self.fk().pos - target.pos))


def _mat_quat(xmat: FloatArray) -> FloatArray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(xmat, dtype=np.float64).reshape(9))
    return quat
