"""The control loop never waits on the twin's lock (a priority inversion under load), and
the dashboard's 3D view spends a fixed budget however many tabs watch."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from robograsp.errors import ConfigError
from robograsp.sim.robot_spec import load_robot_spec
from teleop_app.dashboard.dashboard import SCENE_HZ, SCENE_TAB_BUDGET, scene_every
from teleop_app.devices import sim_robot
from teleop_app.devices.robot import Robot


@pytest.fixture
def robot() -> Iterator[Robot]:
    sim = sim_robot(load_robot_spec("rg6"), "pick_big")
    sim.connect()
    yield sim
    sim.disconnect()


def _wait_for(predicate: Callable[[], bool], timeout: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_a_command_returns_while_another_thread_holds_the_twin(robot: Robot) -> None:
    """A dashboard or camera thread preempted with the lock held must not stall a tick."""
    held, release = threading.Event(), threading.Event()
    outcome: list[bool] = []

    def hold() -> None:
        with robot.lock:
            held.set()
            outcome.append(release.wait(5.0))  # False: nobody let go, the command blocked

    holder = threading.Thread(target=hold)
    holder.start()
    assert held.wait(5.0)
    q0 = robot.twin.arm_qpos()
    goal = q0.copy()
    goal[0] += 0.3
    robot.command(goal, 0.0)
    release.set()
    holder.join()
    assert outcome == [True], "command() waited for the twin's lock"
    # ... and the arm still goes there once physics runs again.
    assert _wait_for(lambda: robot.read_state().q[0] > q0[0] + 0.15)


def test_a_bad_command_raises_in_the_caller(robot: Robot) -> None:
    q = robot.twin.arm_qpos()
    with pytest.raises(ConfigError, match="finite values"):
        robot.command(q[:-1], 0.0)
    bad = q.copy()
    bad[2] = np.nan
    with pytest.raises(ConfigError, match="finite values"):
        robot.command(bad, 0.0)
    with pytest.raises(ConfigError, match="gripper"):
        robot.command(q, float("inf"))


def test_a_reset_forgets_the_last_command(robot: Robot) -> None:
    """The arm returns home on a reset; an old target must not pull it away again."""
    home = robot.twin.arm_qpos()
    away = home.copy()
    away[0] += 0.5
    robot.command(away, 0.0)
    assert _wait_for(lambda: robot.read_state().q[0] > home[0] + 0.2)
    robot.reset_scene()
    time.sleep(0.5)
    assert abs(robot.read_state().q[0] - home[0]) < 0.02


def test_one_tab_sees_the_full_rate_and_many_share_a_budget() -> None:
    assert scene_every(0) == scene_every(1) == 1
    for tabs in range(1, 21):
        per_tab_hz = SCENE_HZ / scene_every(tabs)
        assert tabs * per_tab_hz <= max(SCENE_TAB_BUDGET, SCENE_HZ)
        every = scene_every(tabs)  # and slowed no more than the budget needs:
        assert every == 1 or tabs * SCENE_HZ / (every - 1) > SCENE_TAB_BUDGET
