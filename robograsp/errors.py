"""The exception hierarchy: every error RoboGrasp raises on purpose derives from RoboGraspError.

Messages name the file, field or option at fault and, where there is a fixed set, the valid
choices, so that a user can fix the input without reading a traceback.
"""

from __future__ import annotations

from pathlib import Path


class RoboGraspError(Exception):
    """Root of all deliberate RoboGrasp errors."""


class ConfigError(RoboGraspError):
    """A configuration value, CLI option or spec file field is invalid."""


class RobotSpecError(ConfigError):
    """A robot spec (YAML) is missing a field or names something absent from its MJCF."""


class TaskError(RoboGraspError):
    """A task, target or placement name is unknown or inconsistent."""


class IKError(RoboGraspError):
    """The IK solver failed (for example the QP was infeasible)."""


class EpisodeError(RoboGraspError):
    """An episode file is unreadable, truncated, of the wrong version or violates the schema."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class FrameError(RoboGraspError):
    """An encoded camera frame (stored in an episode or sent by a bus peer) was refused
    before or while decoding: not a JPEG, a header that disagrees with the declared size,
    over a size limit, or undecodable. `where` names the dataset / camera and frame."""

    def __init__(self, where: str, reason: str) -> None:
        self.where = where
        self.reason = reason
        super().__init__(f"{where}: {reason}")


def unknown_choice(kind: str, name: str, choices: list[str] | tuple[str, ...]) -> str:
    """Format the standard 'unknown X; valid: ...' message."""
    return f"unknown {kind} {name!r}; valid choices: {', '.join(sorted(choices))}"
