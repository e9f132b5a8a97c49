"""Grasp-box projection: a hand-computed case and agreement with rendered pixels."""

from __future__ import annotations

import numpy as np
import pytest

from robograsp.sim.twin import Twin
from robograsp.tasks.grasp_box import box_from_points, intrinsics_from_fovy, project_points
from robograsp.tasks.registry import get_task


def test_projection_hand_computed() -> None:
    # A camera 1 m above the origin looking straight down (MuJoCo cameras look along -z,
    # so the identity rotation looks down), image x along world x, image up along world y.
    K = np.array([[100.0, 0, 160.0], [0, 100.0, 120.0], [0, 0, 1]])
    cam = np.eye(4)
    cam[2, 3] = 1.0
    pixels, depth = project_points(np.array([[0.1, 0.05, 0.0], [0.0, 0.0, 0.5]]), K, cam)
    # u = cx + f x / d = 160 + 100 * 0.1 / 1; v = cy - f y / d = 120 - 100 * 0.05 / 1
    np.testing.assert_allclose(pixels[0], [170.0, 115.0])
    np.testing.assert_allclose(depth, [1.0, 0.5])
    np.testing.assert_allclose(pixels[1], [160.0, 120.0])

    # A 0.2 x 0.1 m square centred at (0.1, 0, 0): u in [160, 180], v in [115, 125].
    square = np.array([[0.0, -0.05, 0], [0.2, -0.05, 0], [0.0, 0.05, 0], [0.2, 0.05, 0]])
    box = box_from_points(square, K, cam, 320, 240, class_id=3)
    np.testing.assert_allclose(box, [3, 170 / 320, 120 / 240, 20 / 320, 10 / 240, 1.0])


def test_intrinsics_from_fovy_matches_mujoco_convention() -> None:
    K = intrinsics_from_fovy(90.0, 320, 240)
    # fovy 90 deg: half-height 120 px subtends 45 deg, so f = 120 px.
    np.testing.assert_allclose(K, [[120, 0, 160], [0, 120, 120], [0, 0, 1]])


def test_box_out_of_view_or_behind_camera_is_no_box() -> None:
    K = intrinsics_from_fovy(60.0, 320, 240)
    cam = np.eye(4)
    cam[2, 3] = 1.0
    behind = np.array([[0.0, 0.0, 2.0], [0.1, 0.1, 2.0]])
    assert box_from_points(behind, K, cam, 320, 240, 0)[5] == 0.0
    far_left = np.array([[-50.0, 0.0, 0.0], [-49.0, 0.1, 0.0]])
    assert box_from_points(far_left, K, cam, 320, 240, 0)[5] == 0.0


@pytest.mark.parametrize("task_name,target,colour", [
    ("pick_cup", "red_paper_cup", (0.85, 0.12, 0.12)),
    ("pick_goods", "mnm_box", (0.95, 0.80, 0.10)),
])
def test_box_lands_on_the_object_in_the_rendered_frame(rg6, task_name, target, colour) -> None:
    task = get_task(task_name)
    placement = task.placement(target, 0, np.random.default_rng(0))
    with Twin(rg6, task, target, placement) as twin:
        image = twin.render("front").astype(float)
        box = twin.grasp_box(target)
    h, w = image.shape[:2]
    assert box[5] == 1.0 and box[0] == task.class_names.index(target)
    cx, cy, bw = box[1] * w, box[2] * h, box[3] * w
    # The object's colour dominates a small patch at the box centre ...
    patch = image[int(cy) - 2:int(cy) + 3, int(cx) - 2:int(cx) + 3].reshape(-1, 3)
    hue = np.asarray(colour) / max(colour)
    observed = patch.mean(axis=0) / patch.mean(axis=0).max()
    assert np.abs(observed - hue).max() < 0.25, (observed, hue)
    # ... and is absent well outside the box.
    outside = image[int(cy), min(w - 1, int(cx + bw))].copy()
    outside_hue = outside / outside.max()
    assert np.abs(outside_hue - hue).max() > 0.25
