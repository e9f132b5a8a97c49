"""Shared fixtures. The MuJoCo twin is the test device: nothing here is mocked."""

from __future__ import annotations

import robograsp  # noqa: F401  (offscreen GL default before anything imports mujoco)

import pytest

from robograsp.control.ik import IKController
from robograsp.sim.robot_spec import RobotSpec, load_robot_spec


@pytest.fixture(scope="session")
def rg6() -> RobotSpec:
    return load_robot_spec("rg6")


@pytest.fixture(scope="session")
def rg6_ik(rg6: RobotSpec) -> IKController:
    return IKController(rg6)
