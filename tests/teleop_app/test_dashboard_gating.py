"""The dashboard's motion inputs obey the operator seat: a watcher tab's change to a shared
input (viser shares GUI state between tabs) is put back and never reaches the robot; the
operator's goes through. Real viser server, real app on the twin; the events are the ones
viser would raise for the two tabs."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import viser

from teleop_app.app import TeleopApp
from teleop_app.config import AppConfig
from teleop_app.teleop.operator import Client
from tests.teleop_app.conftest import free_port


def _user_sets(handle: object, value: object, client_id: int) -> None:
    """What viser does when a tab moves an input: store the value, call the callbacks."""
    impl = handle._impl  # type: ignore[attr-defined]  # noqa: SLF001
    impl.value = value
    for cb in list(impl.update_cb):
        cb(viser.GuiEvent(client=None, client_id=client_id, target=handle))


@pytest.fixture
def dashboard_app(tmp_path: Path) -> Iterator[TeleopApp]:
    app = TeleopApp(AppConfig(task="pick_big", xr_http=True, port=free_port(),
                              xr_port=free_port(), out=tmp_path / "rec",
                              cert_dir=tmp_path / "certs"))
    app.start()
    yield app
    app.stop()


def test_a_watcher_tab_cannot_move_the_gripper_or_change_the_task(
        dashboard_app: TeleopApp) -> None:
    app, dash = dashboard_app, dashboard_app.dashboard
    app.seat.connect(Client("dashboard-1", "dashboard 1"))
    app.seat.connect(Client("dashboard-2", "dashboard 2"))
    assert app.seat.allows("dashboard-1")  # tab 1 drives
    task, target = app.robot.twin.task.name, app.robot.twin.target

    _user_sets(dash.gripper, 0.8, client_id=2)  # the watcher drags the shared slider
    assert dash.gripper.value == pytest.approx(app.loop.gripper) and app.loop.gripper == 0.0
    _user_sets(dash.task_dd, "pick_cup", client_id=2)
    assert dash.task_dd.value == task and app.robot.twin.task.name == task
    assert dash.target_dd.value == target
    assert app.seat.ignored == 2

    _user_sets(dash.gripper, 0.6, client_id=1)  # the operator's slider goes through
    # The loop commands it on its next tick (ms); the bound is for a starved CI machine,
    # where 1 s was once not enough for the loop process to be scheduled.
    deadline = time.monotonic() + 10.0
    while app.loop.gripper != pytest.approx(0.6) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert app.loop.gripper == pytest.approx(0.6)
    app.seat.take("dashboard-2")
    _user_sets(dash.task_dd, "pick_cup", client_id=2)  # now tab 2 is the operator
    assert app.robot.twin.task.name == "pick_cup"


def test_the_wrist_slider_turns_the_wrist_in_a_wrist_yaw_task_only(tmp_path: Path) -> None:
    """The dashboard's Wrist yaw slider: the operator's change turns the arm's wrist in
    pick_cup_yaw; a watcher's is put back; in a top-down task the slider is disabled."""
    import numpy as np

    from robograsp.actions import wrist_yaw

    app = TeleopApp(AppConfig(task="pick_cup_yaw", xr_http=True, port=free_port(),
                              xr_port=free_port(), out=tmp_path / "rec",
                              cert_dir=tmp_path / "certs"))
    app.start()
    try:
        dash, down = app.dashboard, app.robot.spec.tool_down

        def arm_deg() -> float:
            return float(np.degrees(wrist_yaw(app.robot.read_state().ee_pose.quat, down)))

        app.seat.connect(Client("dashboard-1", "dashboard 1"))
        app.seat.connect(Client("dashboard-2", "dashboard 2"))
        app.seat.take("dashboard-1")
        assert not dash.wrist.disabled
        _user_sets(dash.wrist, 35.0, client_id=2)  # the watcher: put back, nothing turns
        time.sleep(0.3)
        assert dash.wrist.value == 0.0 and abs(arm_deg()) < 0.5
        _user_sets(dash.wrist, -30.0, client_id=1)  # the operator: the wrist turns to it
        deadline = time.monotonic() + 3.0
        while abs(arm_deg() + 30.0) > 1.0 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert arm_deg() == pytest.approx(-30.0, abs=1.0)
        app.session.reset_scene("pick_big", "big_block")  # a top-down task: home, disabled
        # A command the loop computed before the reset can still land after it and turn the
        # wrist back a little (seen: 0.84 deg on a loaded machine) until the next ticks take
        # it home: wait for the arm, bounded, rather than reading it once.
        # The slider follows the arm at the dashboard's next status update, not at once.
        deadline = time.monotonic() + 10.0
        while not (dash.wrist.disabled and abs(arm_deg()) < 0.5 and abs(dash.wrist.value) <= 1.0
                   ) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert dash.wrist.disabled and abs(arm_deg()) < 0.5, arm_deg()
        assert abs(dash.wrist.value) <= 1.0, dash.wrist.value  # followed the arm back (1 deg steps)
    finally:
        app.stop()
