"""The loop process's side (teleop_app/control/loop_child.py), ticked by hand over real
shared-memory slots with the real IK: it commands while the app keeps the arm state fresh,
and an app that stops refreshing it (stalled, or gone) makes it hold and forget pending
motion, then re-seed from the arm when the state returns."""

from __future__ import annotations

import os
import time

import numpy as np

from robograsp.control.ik import IKController
from robograsp.sim.robot_spec import load_robot_spec
from teleop_app.control import shared
from teleop_app.control.loop import LoopConfig
from teleop_app.control.loop_child import (
    SAFETY_STATES,
    SOURCES,
    STATE_STALE_AFTER,
    ChildLoop,
    SlotRobot,
    SlotXRInput,
)
from teleop_app.devices import sim_robot
from teleop_app.teleop.safety import SafetyConfig


def _status(table: shared.SlotTable) -> tuple[str, str, np.ndarray]:
    row = table["status"].read()
    assert row is not None
    s = shared.STATUS
    return (SOURCES[int(s.scalar(row, "source"))],
            SAFETY_STATES[int(s.scalar(row, "safety_state"))], s.get(row, "commanded")[:3])


def test_the_loop_commands_only_while_the_apps_arm_state_is_fresh() -> None:
    spec = load_robot_spec("rg6")
    n = len(spec.arm_joints)
    state_layout = shared.arm_state_layout(n)
    table = shared.SlotTable.create({
        "xr": shared.XR.size, "state": state_layout.size,
        "command": shared.arm_command_layout(n).size, "plan": shared.PLAN.size,
        "status": shared.STATUS.size})
    twin = sim_robot(spec, "pick_big")  # only for a real arm state; its physics is not run
    twin.connect()
    arm = twin.read_state()
    twin.disconnect()

    def write_state(age: float) -> None:
        table["state"].write(state_layout.pack(
            ready=1.0, written=time.monotonic() - age, stamp=arm.stamp, gripper=arm.gripper,
            ee=arm.ee_pose.as_array(), q=arm.q))

    wake_read, wake_write = os.pipe()
    try:
        write_state(0.0)
        robot = SlotRobot(spec, table["state"], table["command"], wake_write)
        robot.connect()
        loop = ChildLoop(robot, IKController(spec), SlotXRInput("right", table["xr"]),
                         SafetyConfig(), LoopConfig(), table["plan"], table["status"])
        goal = arm.ee_pose.pos + [0.10, 0.0, 0.0]
        loop.set_gizmo_target(goal)
        commands = table["command"].version
        for _ in range(10):
            write_state(0.0)
            loop.tick(0.005)
        source, _, commanded = _status(table)
        assert source == "gizmo" and table["command"].version > commands
        assert os.read(wake_read, 64)  # each target woke the app's link thread
        moved = float(np.linalg.norm(commanded - arm.ee_pose.pos))
        assert moved > 0.01

        write_state(STATE_STALE_AFTER + 0.1)  # the app stopped refreshing it
        commands = table["command"].version
        for _ in range(5):
            loop.tick(0.005)
        source, safety, held = _status(table)
        assert (source, safety) == ("none", "arm offline")
        assert table["command"].version == commands  # nothing sent to a stale arm
        np.testing.assert_allclose(held, commanded, atol=1e-9)

        for _ in range(10):  # the state is back: re-seeded from the arm, gizmo forgotten
            write_state(0.0)
            loop.tick(0.005)
        source, safety, commanded = _status(table)
        assert source == "none" and safety != "arm offline"
        assert table["command"].version > commands
        np.testing.assert_allclose(commanded, arm.ee_pose.pos, atol=1e-6)
    finally:
        os.close(wake_read)
        os.close(wake_write)
        table.close_fd()
