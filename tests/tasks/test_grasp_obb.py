"""Oriented grasp boxes: the smallest rotated rectangle around a grasp region's projection,
in Ultralytics' xywhr convention, in the twin and in recorded episodes (schema version 2),
with version-1 episodes still read."""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from robograsp.collect import CollectConfig, collect, demo_scene
from robograsp.data import schema
from robograsp.data.check import check_dataset, check_episode
from robograsp.data.reader import EpisodeReader
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.twin import Twin
from robograsp.tasks.grasp_box import obb_corners, obb_from_pixels, obb_to_box
from robograsp.tasks.registry import get_task
from tests.boxes import box_iou

W, H = 320, 240


def _rectangle(cu: float, cv: float, long: float, short: float, angle: float) -> np.ndarray:
    along = np.array([math.cos(angle), math.sin(angle)]) * long / 2
    across = np.array([-math.sin(angle), math.cos(angle)]) * short / 2
    c = np.array([cu, cv])
    return np.stack([c - along - across, c + along - across, c + along + across,
                     c - along + across])


@pytest.mark.parametrize("degrees", [0.0, 30.0, 89.0, 90.0, 120.0, 179.0, 210.0, -45.0])
def test_a_rotated_rectangle_comes_back_as_its_centre_sides_and_angle(degrees: float) -> None:
    """w is the long side and the angle its direction in [0, 180) deg from u towards v: a
    rectangle turned by 210 deg is the one turned by 30."""
    angle = math.radians(degrees)
    pixels = _rectangle(150.0, 100.0, 60.0, 20.0, angle)
    obb = obb_from_pixels(pixels, W, H, class_id=2)
    want = math.radians(degrees % 180.0)
    assert obb[0] == 2 and obb[6] == 1.0
    np.testing.assert_allclose(obb[1:5], [150 / W, 100 / H, 60 / W, 20 / W], atol=2e-3)
    assert 0.0 <= obb[5] < math.pi
    assert min(abs(obb[5] - want), math.pi - abs(obb[5] - want)) < 0.01, (obb[5], want)
    # Its corners are the rectangle's (in some order round it), and its axis-aligned box
    # bounds them.
    corners = obb_corners(obb, W, H)
    for p in pixels:
        assert np.min(np.linalg.norm(corners - p, axis=1)) < 0.5
    box = obb_to_box(obb, W, H)
    assert box[1] * W == pytest.approx((pixels[:, 0].min() + pixels[:, 0].max()) / 2, abs=0.5)
    assert box[3] * W == pytest.approx(np.ptp(pixels[:, 0]), abs=0.5)


def test_a_turned_mugs_oriented_box_turns_with_it_and_stays_tight() -> None:
    """PickCup-yaw: over six headings of the grey mug, the handle's oriented box turns
    (its angle spans more than 30 deg), is never larger than the axis-aligned box of the
    same region, and overlaps it (it is the same region)."""
    robot, task = load_robot_spec("rg6"), get_task("pick_cup_yaw")
    angles = []
    for i in range(6):
        placement = demo_scene(task, "grey_mug", 0, i)[1]
        with Twin(robot, task, "grey_mug", placement) as twin:
            obb, box = twin.grasp_obb("grey_mug"), twin.grasp_box("grey_mug")
        assert obb[6] == 1.0 and box[5] == 1.0
        area_obb = obb[3] * obb[4] * W * W
        area_box = box[3] * W * box[4] * H
        assert area_obb <= area_box * 1.01, (area_obb, area_box)
        assert box_iou(obb_to_box(obb, W, H), box) > 0.6
        angles.append(obb[5])
    # Angles live on a half turn (0 and 179 deg are 1 deg apart).
    apart = max(min(abs(a - b), math.pi - abs(a - b)) for a in angles for b in angles)
    assert apart > math.radians(30), np.degrees(angles)


def test_recorded_episodes_carry_oriented_boxes_and_version_1_files_still_read(
        tmp_path: Path) -> None:
    result = collect(CollectConfig(task="pick_cup_yaw", target="grey_mug", episodes=1,
                                   out=tmp_path / "v2", seed=4), progress=False)
    path = result.paths[0]
    with EpisodeReader(path) as ep:
        obb, boxes = ep.array(schema.GRASP_OBB), ep.array(schema.GRASP_BOX)
        object_obbs = ep.array(schema.OBJECT_OBBS)
        target = ep.meta.object_names.index(ep.meta.target)
    with h5py.File(path) as f:
        assert f.attrs["version"] == schema.VERSION == 2
    assert obb.shape == (len(boxes), 7) and object_obbs.shape == (len(boxes),
                                                                  len(object_obbs[0]), 7)
    np.testing.assert_array_equal(object_obbs[:, target], obb)
    seen = boxes[:, 5] > 0
    assert np.all(obb[seen, 6] == 1.0) and np.all((obb[:, 5] >= 0) & (obb[:, 5] < np.pi))
    assert check_dataset(tmp_path / "v2").ok

    # A version-1 file: the same episode without the oriented boxes.
    old = tmp_path / "v1" / path.name
    old.parent.mkdir()
    old.write_bytes(path.read_bytes())
    with h5py.File(old, "a") as f:
        del f[schema.GRASP_OBB], f[schema.OBJECT_OBBS]
        f.attrs["version"] = 1
    assert check_episode(old) == []
    with EpisodeReader(old) as ep:
        assert not ep.has(schema.GRASP_OBB)
        np.testing.assert_array_equal(ep.array(schema.GRASP_BOX), boxes)

    # A bad angle is named with its field and step.
    with h5py.File(path, "a") as f:
        f[schema.GRASP_OBB][3, 5] = 4.0
    assert any("observations/grasp_obb: obb angle outside [0, pi) at step 3" in p
               for p in check_episode(path)), check_episode(path)
