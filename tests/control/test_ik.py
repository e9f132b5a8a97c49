"""IKController on two different arms, checked against an independent forward kinematics.

"Independent" means a fresh MjModel/MjData of the robot's MJCF and plain mj_kinematics, not
the controller's own mink configuration. Workspace: the table region the tasks use, with the
tool top-down (identity quaternion: fingers along -z, closing along y).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from robograsp.actions import Action
from robograsp.control.ee_controller import EEController
from robograsp.control.ik import IKController
from robograsp.errors import ConfigError
from robograsp.geometry import Pose
from robograsp.sim.robot_spec import RobotSpec, load_robot_spec
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task

ARM_B_YAML = Path(__file__).resolve().parents[1] / "assets" / "arm_b" / "arm_b.yaml"
ROBOTS = {"rg6": "rg6", "arm_b": str(ARM_B_YAML)}
# Both arms' tool sites use the RG6 convention (approach -z, closing y): top-down is the
# identity; tests/sim/test_robot_spec.py covers a site of another convention.
TOP_DOWN = np.array([1.0, 0.0, 0.0, 0.0])

WORKSPACE_LO = np.array([0.35, -0.2, 0.02])
WORKSPACE_HI = np.array([0.65, 0.2, 0.35])
N_TARGETS = 10


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def spec(request: pytest.FixtureRequest) -> RobotSpec:
    return load_robot_spec(ROBOTS[request.param])


class IndependentFK:
    """Tool-site pose from a fresh model of the robot's MJCF."""

    def __init__(self, spec: RobotSpec) -> None:
        self.spec = spec
        self.model = mujoco.MjModel.from_xml_path(str(spec.mjcf))
        self.qadr = [self.model.jnt_qposadr[self.model.joint(j).id] for j in spec.arm_joints]
        self.jnt_range = np.array([self.model.joint(j).range for j in spec.arm_joints])

    def __call__(self, q_arm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        data = mujoco.MjData(self.model)
        data.qpos[self.qadr] = q_arm
        mujoco.mj_kinematics(self.model, data)
        site = data.site(self.spec.ee_site)
        return site.xpos.copy(), site.xmat.reshape(3, 3).copy()


def rotation_error_deg(rot: np.ndarray, target_quat: np.ndarray) -> float:
    target = np.zeros(9)
    mujoco.mju_quat2Mat(target, target_quat)
    rel = target.reshape(3, 3).T @ rot
    return float(np.degrees(np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0))))


def assert_within_limits(q: np.ndarray, fk: IndependentFK) -> None:
    lo, hi = fk.jnt_range[:, 0], fk.jnt_range[:, 1]
    assert np.all(q >= lo - 1e-6) and np.all(q <= hi + 1e-6), (q, fk.jnt_range)


def test_home_is_top_down_at_expected_pose(spec: RobotSpec) -> None:
    pos, rot = IndependentFK(spec)(np.asarray(spec.home_qpos))
    assert np.linalg.norm(pos - [0.45, 0.0, 0.30]) < 1e-3
    assert rotation_error_deg(rot, TOP_DOWN) < 0.5
    # The controller's own FK agrees with the independent one.
    ik = IKController(spec)
    np.testing.assert_allclose(ik.fk().pos, pos, atol=1e-9)


def test_reaches_random_workspace_targets(spec: RobotSpec) -> None:
    fk = IndependentFK(spec)
    ik = IKController(spec)
    rng = np.random.default_rng(20240611)
    targets = rng.uniform(WORKSPACE_LO, WORKSPACE_HI, size=(N_TARGETS, 3))
    for pos_target in targets:  # every one must be reached: each miss fails here
        target = Pose.make(pos_target, TOP_DOWN)
        ik.reset(np.asarray(spec.home_qpos))
        q = ik.solve(target)
        pos, rot = fk(q)
        pos_err = float(np.linalg.norm(pos - pos_target))
        rot_err = rotation_error_deg(rot, TOP_DOWN)
        assert pos_err < 2e-3, f"{spec.name}: target {pos_target} missed by {pos_err * 1e3:.2f} mm"
        assert rot_err < 1.0, f"{spec.name}: target {pos_target} tilted {rot_err:.2f} deg"
        assert_within_limits(q, fk)


def test_velocity_limits_per_step(spec: RobotSpec) -> None:
    ik = IKController(spec)
    limits = np.asarray(spec.velocity_limits)
    far = Pose.make([0.65, -0.2, 0.02], TOP_DOWN)  # far from home (0.45, 0, 0.30)
    for dt in (0.01, 0.02):
        ik.reset(np.asarray(spec.home_qpos))
        ratios = []
        for _ in range(10):
            q_before = ik.q
            q_after = ik.step(far, dt)
            dq = np.abs(q_after - q_before)
            assert np.all(dq <= limits * dt + 1e-6), (dt, dq, limits * dt)
            ratios.append(float(np.max(dq / (limits * dt))))
        # The target is far enough that the limit actually binds (the check is not vacuous).
        assert ratios[0] > 0.99


def test_joint_limits_respected_under_stress(spec: RobotSpec) -> None:
    """Targets behind the base, below the table and far away push joints to their limits."""
    fk = IndependentFK(spec)
    ik = IKController(spec)
    closest = np.inf
    for pos_target in ([-0.5, 0.0, 0.3], [0.5, 0.0, -0.4], [0.0, 0.9, 0.9]):
        ik.reset(np.asarray(spec.home_qpos))
        target = Pose.make(pos_target, TOP_DOWN)
        for _ in range(300):
            q = ik.step(target, 0.02)
            assert_within_limits(q, fk)
            margin = np.minimum(q - fk.jnt_range[:, 0], fk.jnt_range[:, 1] - q)
            closest = min(closest, float(np.min(margin)))
    assert closest < 1e-3  # some joint was driven onto its limit (behind the base: the yaw)


def test_unreachable_target_does_not_raise(spec: RobotSpec) -> None:
    fk = IndependentFK(spec)
    ik = IKController(spec)
    start, _ = fk(np.asarray(spec.home_qpos))
    target = Pose.make(start + [2.0, 0.0, 0.0], TOP_DOWN)  # 2 m beyond the home tool pose
    q = ik.solve(target, max_steps=300)
    pos, rot = fk(q)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(pos)) and np.all(np.isfinite(rot))
    assert np.linalg.norm(pos - target.pos) < np.linalg.norm(start - target.pos) - 0.1
    assert_within_limits(q, fk)


def test_step_rejects_bad_dt(spec: RobotSpec) -> None:
    ik = IKController(spec)
    with pytest.raises(ConfigError, match="dt must be > 0"):
        ik.step(Pose.make([0.45, 0.0, 0.3]), 0.0)


def test_twin_tracks_targets(spec: RobotSpec) -> None:
    """EEController on the pick_big twin: the measured tool settles within 3 mm of targets."""
    task = get_task("pick_big")
    placement = task.placement(None, 0, np.random.default_rng(0))
    targets = ([0.40, -0.10, 0.12], [0.58, 0.15, 0.25], [0.50, 0.0, 0.06])
    with Twin(spec, task, None, placement) as twin:
        ee = EEController(twin, IKController(spec))
        for pos_target in targets:
            ee.run(Action(np.asarray(pos_target), 0.0), duration=1.5)
            measured = twin.ee_pose()
            err = float(np.linalg.norm(measured.pos - pos_target))
            assert err < 3e-3, f"{spec.name}: tool {measured.pos} is {err * 1e3:.2f} mm off"
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, measured.quat)
            assert rotation_error_deg(rot.reshape(3, 3), TOP_DOWN) < 1.0
