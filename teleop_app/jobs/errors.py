"""The jobs' errors: each names the argument, job or limit at fault (the API answers 400,
404 or 429 by class, see api.py)."""

from __future__ import annotations

from robograsp.errors import RoboGraspError


class JobError(RoboGraspError):
    """A job request is invalid, or a job cannot be found or changed."""


class CommandNotAllowedError(JobError):
    """The command is not one of ALLOWED, or its arguments do not parse or are refused."""


class JobPathError(CommandNotAllowedError):
    """A path argument of a job points outside the data roots or at something it must not
    overwrite; the message names the argument."""


class UnknownJobError(JobError):
    """No job has this id."""


class QueueFullError(JobError):
    """Too many jobs are queued or running; the message gives the limit."""
