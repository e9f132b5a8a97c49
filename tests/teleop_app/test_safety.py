"""The safety filter's properties: workspace, speed, jumps, invalid input, watchdog."""

from __future__ import annotations

import numpy as np
import pytest

from robograsp.errors import ConfigError
from robograsp.geometry import Pose
from teleop_app.teleop.safety import SafetyConfig, SafetyFilter

DT = 0.005
CFG = SafetyConfig()


def make(start=(0.5, 0.0, 0.3)) -> SafetyFilter:
    return SafetyFilter(CFG, Pose.make(start))


def test_commanded_target_never_leaves_the_workspace() -> None:
    f = make()
    rng = np.random.default_rng(0)
    desired = np.array([0.5, 0.0, 0.3])
    for _ in range(5000):
        desired = desired + rng.normal(0, 0.01, 3)  # a random walk far outside the box
        out = f.step(Pose.make(desired), DT)
        assert np.all(out.pos >= np.array(CFG.workspace_min) - 1e-12)
        assert np.all(out.pos <= np.array(CFG.workspace_max) + 1e-12)
    assert f.stats.clamped_workspace > 0


def test_step_never_exceeds_the_speed_limit() -> None:
    f = make()
    previous = f.commanded.pos
    for k in range(200):
        target = np.array([0.5 + 0.1 * np.sin(k), 0.1 * np.cos(k), 0.3])
        out = f.step(Pose.make(target), DT)
        assert np.linalg.norm(out.pos - previous) <= CFG.max_speed * DT + 1e-12
        previous = out.pos


def test_a_jump_is_rejected_and_the_target_holds() -> None:
    f = make()
    before = f.commanded.pos.copy()
    out = f.step(Pose.make(before + [0.0, CFG.jump_threshold + 0.01, 0.0]), DT)
    np.testing.assert_array_equal(out.pos, before)
    assert f.stats.rejected_jumps == 1 and f.stats.state == "jump rejected"
    # Normal motion afterwards is followed again.
    out = f.step(Pose.make(before + [0.001, 0.0, 0.0]), DT)
    assert out.pos[0] > before[0]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_targets_are_rejected(bad: float) -> None:
    f = make()
    before = f.commanded.pos.copy()
    out = f.step(Pose(np.array([0.5, bad, 0.3]), np.array([1.0, 0, 0, 0])), DT)
    np.testing.assert_array_equal(out.pos, before)
    assert f.stats.rejected_invalid == 1


def test_stale_pose_holds() -> None:
    f = make()
    before = f.commanded.pos.copy()
    out = f.step(Pose.make(before + [0.01, 0, 0]), DT, age=CFG.stale_after + 0.01)
    np.testing.assert_array_equal(out.pos, before)
    assert f.stats.state == "stale" and f.stats.stale_holds == 1


def test_rotation_rate_is_limited() -> None:
    f = make()
    half_turn = Pose.make(f.commanded.pos, (0.0, 0.0, 0.0, 1.0))  # 180 deg about z
    out = f.step(half_turn, DT)
    angle = 2 * np.arccos(min(1.0, abs(out.quat[0])))
    assert angle == pytest.approx(CFG.max_angular_speed * DT, rel=1e-6)


def test_bad_config_is_refused_with_the_field_name() -> None:
    with pytest.raises(ConfigError, match="workspace_min"):
        SafetyConfig(workspace_min=(1.0, 0.0, 0.0), workspace_max=(0.5, 1.0, 1.0))
    with pytest.raises(ConfigError, match="max_speed"):
        SafetyConfig(max_speed=0.0)
