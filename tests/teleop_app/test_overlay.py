"""What the operator sees on the front camera: in a wrist-yaw task the twin's boxes are drawn
rotated, on the dashboard and in the headset alike (one function, overlay.py), so the way a
turned mug's handle points is the way the box on screen points."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from robograsp.collect import demo_scene
from robograsp.detection.draw import HIGHLIGHT
from robograsp.sim.observe import observe
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.twin import Twin
from robograsp.tasks.grasp_box import obb_corners
from robograsp.tasks.registry import get_task
from teleop_app.perception.overlay import camera_views
from tests.teleop_app.conftest import start_app


def _marked(image: np.ndarray, u: float, v: float, r: int = 1) -> bool:
    """The highlight colour within r px of (u, v)."""
    u, v = int(round(u)), int(round(v))
    patch = image[max(0, v - r):v + r + 1, max(0, u - r):u + r + 1]
    return bool(np.all(patch == HIGHLIGHT, axis=-1).any())


def test_a_turned_mug_is_outlined_by_its_rotated_box_in_a_wrist_yaw_task() -> None:
    robot, task = load_robot_spec("rg6"), get_task("pick_cup_yaw")
    turned = 0
    for i in range(4):
        placement = demo_scene(task, "grey_mug", 0, i)[1]
        with Twin(robot, task, "grey_mug", placement) as twin:
            snap = observe(twin)
        names = task.class_names
        rotated = camera_views(snap, None, names, None, oriented=True)["front"]
        aligned = camera_views(snap, None, names, None)["front"]
        h, w = rotated.shape[:2]
        obb, box = snap.grasp_obb, snap.grasp_box
        corners = obb_corners(obb, w, h)
        sides = (corners + np.roll(corners, -1, axis=0)) / 2  # the middle of each side
        # The target's rotated box is drawn in the highlight colour, corners and sides.
        assert all(_marked(rotated, u, v, 2) for u, v in [*corners, *sides]), i
        x0, x1 = (box[1] - box[3] / 2) * w, (box[1] + box[3] / 2) * w
        y0, y1 = (box[2] - box[4] / 2) * h, (box[2] + box[4] / 2) * h
        square = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        assert all(_marked(aligned, u, v) for u, v in square), i
        if min(obb[5], np.pi - obb[5], abs(obb[5] - np.pi / 2)) > np.radians(15):
            # Turned off the image axes (seen: 16-17 deg): the rotated outline cuts at
            # least two corners of the axis-aligned one (seen: 2 or 3 of 4).
            turned += 1
            assert sum(not _marked(rotated, u, v) for u, v in square) >= 2, i
    assert turned >= 2, "fewer than two scenes turned the mug off the image axes"


def test_the_headset_panel_of_a_wrist_yaw_task_is_drawn_rotated(tmp_path: Path) -> None:
    app = start_app(tmp_path, task="pick_cup_yaw", target="grey_mug")
    try:
        snap = app.rig.latest()
        assert snap is not None
        names = app.robot.twin.task.class_names
        shown = app.video.annotate(snap)["front"]
        assert np.array_equal(shown, camera_views(snap, None, names, None,
                                                  oriented=True)["front"])
    finally:
        app.stop()
