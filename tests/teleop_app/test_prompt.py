"""Prompt boxes: pixel boxes, and the screen -> image-pixel mapping of the dashboard."""

from __future__ import annotations

import numpy as np
import pytest

from teleop_app.dashboard.prompt_view import FEED_CENTER, FEED_WXYZ, METRES_PER_PX
from teleop_app.perception.prompt import FeedPlane, PromptBox, PromptError, ViewCamera, box_at

W, H = 320, 240


def test_screen_to_pixel_round_trip() -> None:
    plane = FeedPlane.from_pose(FEED_CENTER, FEED_WXYZ, METRES_PER_PX, W, H)
    assert np.allclose(plane.right, [1, 0, 0]) and np.allclose(plane.down, [0, 0, -1])
    rng = np.random.default_rng(0)
    for _ in range(20):
        # A viewer somewhere in front of the plane, looking roughly at it.
        eye = FEED_CENTER - plane.normal * rng.uniform(0.2, 1.0) + rng.normal(0, 0.05, 3)
        forward = FEED_CENTER + rng.normal(0, 0.03, 3) - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0, 0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        rot = np.stack([right, down, forward], axis=1)
        w = np.sqrt(max(1e-12, 1 + np.trace(rot))) / 2
        q = np.array([w, (rot[2, 1] - rot[1, 2]) / (4 * w), (rot[0, 2] - rot[2, 0]) / (4 * w),
                      (rot[1, 0] - rot[0, 1]) / (4 * w)])
        cam = ViewCamera(eye, q, np.deg2rad(rng.uniform(30, 70)), rng.uniform(1.0, 2.0))
        for u, v in rng.uniform([0, 0], [W, H], (5, 2)):
            screen = cam.project(plane.world(u, v))
            hit = plane.pixel(*cam.ray(screen))
            assert hit is not None and np.allclose(hit, (u, v), atol=1e-6)


def test_ray_away_from_the_plane_misses() -> None:
    plane = FeedPlane.from_pose(FEED_CENTER, FEED_WXYZ, METRES_PER_PX, W, H)
    eye = FEED_CENTER - plane.normal
    assert plane.pixel(eye, -plane.normal) is None
    assert plane.pixel(eye, plane.right) is None


def test_prompt_box_pixels_and_grasp_box() -> None:
    box = PromptBox.from_corners((200.0, 180.0), (40.0, 20.0), 2, W, H)
    assert (box.x0, box.y0, box.x1, box.y1) == (40.0, 20.0, 200.0, 180.0)
    g = box.grasp_box()
    assert np.allclose(g, (2, 120 / W, 100 / H, 160 / W, 160 / H, 1.0))
    back = PromptBox.from_grasp_box(np.array(g), W, H)
    assert np.allclose((back.x0, back.y0, back.x1, back.y1), (40, 20, 200, 180))
    clipped = PromptBox.from_corners((-10.0, -5.0), (400.0, 300.0), 0, W, H)
    assert clipped.pixels() == (0, 0, W, H)
    with pytest.raises(PromptError, match="too small"):
        PromptBox.from_corners((10.0, 10.0), (11.0, 50.0), 0, W, H)
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(PromptError, match="finite"):
            PromptBox.from_corners((bad, 10.0), (200.0, 150.0), 0, W, H)
        with pytest.raises(PromptError, match="finite"):
            PromptBox.from_corners((10.0, 10.0), (200.0, bad), 0, W, H)


def test_click_picks_the_smallest_detection_under_it() -> None:
    boxes = np.array([[0, 0.5, 0.5, 0.8, 0.8, 1.0], [1, 0.5, 0.5, 0.2, 0.2, 0.9],
                      [2, 0.5, 0.5, 0.1, 0.1, 0.0]])  # the last: not detected
    assert box_at(boxes, 160, 120, W, H)[0] == 1
    assert box_at(boxes, 60, 40, W, H)[0] == 0
    assert box_at(boxes, 2, 2, W, H) is None
