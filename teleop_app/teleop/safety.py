"""The safety filter between any teleop source and the IK: what may reach the arm.

Every control tick the desired target passes through, in order:
1. rejection of non-finite targets and of jumps larger than `jump_threshold` from the
   last commanded target (a tracking glitch, a re-centred reference space): held, counted;
2. per-step limits on translation and rotation (a velocity limit at the loop rate);
3. the workspace box clamp.
The watchdog lives here too: a source silent for more than `stale_after` holds the arm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robograsp.errors import ConfigError
from robograsp.geometry import FloatArray, Pose, rotation_angle


@dataclass(frozen=True)
class SafetyConfig:
    """Limits, all in the robot base frame.

    workspace_min / workspace_max: box the tool target must stay in [m].
    max_speed: translation limit [m/s]; max_angular_speed: rotation limit [rad/s].
    jump_threshold: a desired target further than this from the last command is rejected [m].
    stale_after: hold when the newest pose is older than this [s].
    """

    workspace_min: tuple[float, float, float] = (0.20, -0.40, 0.02)
    workspace_max: tuple[float, float, float] = (0.80, 0.40, 0.55)
    max_speed: float = 0.5
    max_angular_speed: float = 1.5
    jump_threshold: float = 0.15
    stale_after: float = 0.2

    def __post_init__(self) -> None:
        if any(lo >= hi for lo, hi in zip(self.workspace_min, self.workspace_max)):
            raise ConfigError(f"SafetyConfig workspace_min {self.workspace_min} must be below "
                              f"workspace_max {self.workspace_max} on every axis")
        for name in ("max_speed", "max_angular_speed", "jump_threshold", "stale_after"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"SafetyConfig.{name} must be > 0")


@dataclass
class SafetyStats:
    rejected_jumps: int = 0
    rejected_invalid: int = 0
    clamped_steps: int = 0
    clamped_workspace: int = 0
    stale_holds: int = 0
    state: str = "ok"


class SafetyFilter:
    """Turns desired targets into safe commanded targets, one control tick at a time."""

    def __init__(self, config: SafetyConfig, start: Pose) -> None:
        self.config = config
        self.stats = SafetyStats()
        self._lo = np.asarray(config.workspace_min)
        self._hi = np.asarray(config.workspace_max)
        self.commanded = Pose.make(np.clip(start.pos, self._lo, self._hi), start.quat)

    def reset(self, pose: Pose) -> None:
        """Re-seed from where the arm is (e.g. after a reconnect)."""
        self.commanded = Pose.make(np.clip(pose.pos, self._lo, self._hi), pose.quat)

    def hold(self, reason: str) -> Pose:
        if reason == "stale":
            self.stats.stale_holds += 1
        self.stats.state = reason
        return self.commanded

    def step(self, desired: Pose | None, dt: float, age: float = 0.0) -> Pose:
        """The commanded target for this tick; `age` [s] is how old the desired pose is."""
        if desired is None:
            self.stats.state = "hold"
            return self.commanded
        if age > self.config.stale_after:
            return self.hold("stale")
        if not (np.all(np.isfinite(desired.pos)) and np.all(np.isfinite(desired.quat))):
            self.stats.rejected_invalid += 1
            return self.hold("rejected")
        delta = desired.pos - self.commanded.pos
        dist = float(np.linalg.norm(delta))
        if dist > self.config.jump_threshold:
            self.stats.rejected_jumps += 1
            return self.hold("jump rejected")
        max_step = self.config.max_speed * dt
        state = "ok"
        if dist > max_step:
            delta *= max_step / dist
            self.stats.clamped_steps += 1
            state = "speed limited"
        pos = self.commanded.pos + delta
        clipped = np.clip(pos, self._lo, self._hi)
        if not np.allclose(clipped, pos):
            self.stats.clamped_workspace += 1
            state = "at workspace limit"
        quat = _limit_rotation(self.commanded.quat, desired.quat,
                               self.config.max_angular_speed * dt)
        self.commanded = Pose.make(clipped, quat)
        self.stats.state = state
        return self.commanded


def _limit_rotation(q_from: FloatArray, q_to: FloatArray, max_angle: float) -> FloatArray:
    """Slerp from q_from towards q_to by at most `max_angle` [rad]."""
    angle = rotation_angle(q_from, q_to)
    if angle <= max_angle or angle < 1e-9:
        return np.asarray(q_to, dtype=np.float64)
    q_to = np.asarray(q_to) if float(np.dot(q_from, q_to)) >= 0 else -np.asarray(q_to)
    t = max_angle / angle
    theta = np.arccos(np.clip(float(np.dot(q_from, q_to)), -1.0, 1.0))
    out = (np.sin((1 - t) * theta) * np.asarray(q_from) + np.sin(t * theta) * q_to) / np.sin(theta)
    return out / np.linalg.norm(out)
