"""Clutch re-anchoring and headset calibration."""

from __future__ import annotations

import numpy as np

from robograsp.geometry import Pose
from teleop_app.teleop.clutch import XR_TO_BASE, Calibration, Clutch

I3 = np.eye(3)


def test_motion_is_relative_to_the_engage_pose() -> None:
    clutch = Clutch()
    target0 = Pose.make((0.5, 0.0, 0.3))
    clutch.engage(np.array([1.0, 2.0, 3.0]), I3, target0)
    out = clutch.target(np.array([1.1, 2.0, 2.95]), I3)
    np.testing.assert_allclose(out.pos, [0.6, 0.0, 0.25])


def test_release_holds_and_reengage_reanchors() -> None:
    clutch = Clutch()
    clutch.engage(np.zeros(3), I3, Pose.make((0.5, 0.0, 0.3)))
    moved = clutch.target(np.array([0.05, 0.0, 0.0]), I3)
    clutch.release()
    assert clutch.target(np.array([0.5, 0.5, 0.5]), I3) is None  # hold
    # The hand came back somewhere else; re-engaging anchors there, no jump.
    clutch.engage(np.array([0.5, 0.5, 0.5]), I3, moved)
    np.testing.assert_allclose(clutch.target(np.array([0.5, 0.5, 0.5]), I3).pos, moved.pos)
    np.testing.assert_allclose(clutch.target(np.array([0.5, 0.52, 0.5]), I3).pos,
                               moved.pos + [0.0, 0.02, 0.0])


def test_motion_scale() -> None:
    clutch = Clutch(scale=0.5)
    clutch.engage(np.zeros(3), I3, Pose.make((0.5, 0.0, 0.3)))
    np.testing.assert_allclose(clutch.target(np.array([0.1, 0, 0]), I3).pos, [0.55, 0, 0.3])


def test_default_calibration_maps_xr_axes_to_the_base() -> None:
    cal = Calibration.default()
    np.testing.assert_allclose(cal.vector([0, 0, -1]), [1, 0, 0])   # forward -> +x
    np.testing.assert_allclose(cal.vector([1, 0, 0]), [0, -1, 0])   # right -> -y
    np.testing.assert_allclose(cal.vector([0, 1, 0]), [0, 0, 1])    # up -> +z
    assert np.allclose(XR_TO_BASE @ XR_TO_BASE.T, I3) and np.linalg.det(XR_TO_BASE) > 0


def test_calibration_from_a_turned_head_makes_its_forward_the_base_x() -> None:
    yaw = np.deg2rad(70.0)  # the operator stands turned 70 deg to the left (about XR +y)
    head = np.array([np.cos(yaw / 2), 0.0, np.sin(yaw / 2), 0.0])
    cal = Calibration.from_head(head)
    forward_xr = np.array([-np.sin(yaw), 0.0, -np.cos(yaw)])
    np.testing.assert_allclose(cal.vector(forward_xr), [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(cal.vector([0, 1, 0]), [0, 0, 1], atol=1e-9)
    # Pitching the head down while calibrating does not tilt the frame.
    pitch = np.deg2rad(-30.0)
    q_pitch = np.array([np.cos(pitch / 2), np.sin(pitch / 2), 0.0, 0.0])
    w1, v1 = head[0], head[1:]
    w2, v2 = q_pitch[0], q_pitch[1:]
    combined = np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])
    cal2 = Calibration.from_head(combined)
    np.testing.assert_allclose(cal2.rotation, cal.rotation, atol=1e-9)


def _about(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    """(3, 3) rotation by `angle` about a unit `axis`."""
    from robograsp.geometry import quat_to_mat
    a = np.asarray(axis, dtype=np.float64)
    return quat_to_mat([np.cos(angle / 2), *(np.sin(angle / 2) * a)])


def test_rolling_the_controller_turns_the_wrist_in_a_yaw_task() -> None:
    """Wrist-yaw tasks: the controller's roll about its own forward axis (XR -z) turns the
    tool about its approach axis; pitching or turning the controller does not, and the
    turn stops at the actions' +-90 deg. In a top-down task the roll changes nothing."""
    from robograsp.actions import tool_orientation, wrist_yaw
    from robograsp.sim.robot_spec import load_robot_spec

    down = load_robot_spec("rg6").tool_down
    hand0 = XR_TO_BASE @ _about((0, 1, 0), 0.4)  # the controller held turned a little
    start = Pose.make((0.5, 0.0, 0.3), tool_orientation(down, 0.2))
    yaw_clutch, plain = Clutch(turn_wrist=down), Clutch()
    for clutch in (yaw_clutch, plain):
        clutch.engage(np.zeros(3), hand0, start)

    def turn(clutch: Clutch, local: np.ndarray) -> float:
        out = clutch.target(np.array([0.01, 0.0, 0.0]), hand0 @ local)
        assert out is not None
        np.testing.assert_allclose(out.pos, [0.51, 0.0, 0.3])
        # Still top-down: only turned about base z.
        np.testing.assert_allclose(out.quat, tool_orientation(down, wrist_yaw(out.quat, down)),
                                   atol=1e-9)
        return wrist_yaw(out.quat, down)

    forward = (0.0, 0.0, -1.0)
    # Clockwise as the operator sees it from behind: the gripper turns clockwise from above.
    assert abs(turn(yaw_clutch, _about(forward, 0.5)) - (0.2 - 0.5)) < 1e-9
    assert abs(turn(yaw_clutch, _about(forward, -0.6)) - (0.2 + 0.6)) < 1e-9
    assert abs(turn(yaw_clutch, _about((1, 0, 0), 0.7)) - 0.2) < 1e-9  # pitch: no turn
    assert abs(turn(yaw_clutch, _about((0, 1, 0), 0.7)) - 0.2) < 1e-9  # heading: no turn
    assert abs(turn(yaw_clutch, _about(forward, 2.5)) - (-np.pi / 2)) < 1e-9  # the limit
    assert abs(turn(plain, _about(forward, 0.5)) - 0.2) < 1e-9  # top-down task: held
