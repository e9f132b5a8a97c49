"""Grasp boxes: a grasp region projected into a camera image.

A grasp box is (class_id, cx, cy, w, h, confidence) with the centre and size normalised by
the image width and height, the layout of /observations/grasp_box. An oriented grasp box
(/observations/grasp_obb, schema.OBB_FIELDS) is the smallest rotated rectangle around the
same projected region: (class_id, cx, cy, w, h, angle, confidence), the centre normalised as
above, both side lengths divided by the image *width* (one scale, so the angle survives
normalisation), w the long side and `angle` its direction in [0, pi) rad, measured from the
image's u axis towards v (clockwise on screen): Ultralytics' xywhr convention. Projection uses a pinhole
camera in MuJoCo's convention (the camera looks along its -z axis, y up, x right) and the
image convention (u right, v down, origin at the top-left corner of the top-left pixel).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from robograsp.data.schema import NO_BOX, NO_OBB
from robograsp.geometry import FloatArray


def intrinsics_from_fovy(fovy_deg: float, width: int, height: int) -> FloatArray:
    """(3, 3) pinhole matrix of a MuJoCo camera with vertical field of view `fovy_deg`."""
    f = (height / 2.0) / np.tan(np.deg2rad(fovy_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def project_points(points: FloatArray, intrinsics: FloatArray, cam_to_world: FloatArray
                   ) -> tuple[FloatArray, FloatArray]:
    """Project (N, 3) world points; returns (N, 2) pixels (u, v) and (N,) depths [m].

    Depth is the distance along the viewing direction; points behind the camera have
    depth <= 0 and meaningless pixels.
    """
    rot, pos = cam_to_world[:3, :3], cam_to_world[:3, 3]
    p_cam = (np.asarray(points, dtype=np.float64) - pos) @ rot  # = R^T (p - t), row-wise
    depth = -p_cam[:, 2]
    safe = np.where(depth > 1e-9, depth, 1e-9)
    u = intrinsics[0, 2] + intrinsics[0, 0] * p_cam[:, 0] / safe
    v = intrinsics[1, 2] - intrinsics[1, 1] * p_cam[:, 1] / safe
    return np.stack([u, v], axis=1), depth


def _visible_pixels(points: FloatArray, intrinsics: FloatArray, cam_to_world: FloatArray,
                    width: int, height: int
                    ) -> tuple[FloatArray, tuple[float, float, float, float]] | None:
    """The (N, 2) pixels of `points` and their extent clipped to the image (u0, v0, u1,
    v1), or None where no box can be drawn from them: a point behind the camera, or a
    clipped extent under a pixel (out of view)."""
    pixels, depth = project_points(points, intrinsics, cam_to_world)
    if np.any(depth <= 0):
        return None
    u0, v0 = np.clip(pixels.min(axis=0), 0, [width, height])
    u1, v1 = np.clip(pixels.max(axis=0), 0, [width, height])
    return None if u1 - u0 < 1.0 or v1 - v0 < 1.0 else (pixels, (u0, v0, u1, v1))


def box_from_points(points: FloatArray, intrinsics: FloatArray, cam_to_world: FloatArray,
                    width: int, height: int, class_id: int) -> FloatArray:
    """The (6,) grasp box bounding the projection of `points`, clipped to the image.

    Confidence is 1 when the box is visible and NO_BOX when it is entirely out of view
    or any point is behind the camera.
    """
    visible = _visible_pixels(points, intrinsics, cam_to_world, width, height)
    if visible is None:
        return np.array(NO_BOX)
    u0, v0, u1, v1 = visible[1]
    return np.array([float(class_id), (u0 + u1) / 2 / width, (v0 + v1) / 2 / height,
                     (u1 - u0) / width, (v1 - v0) / height, 1.0])


def obb_from_pixels(pixels: FloatArray, width: int, height: int, class_id: int,
                    confidence: float = 1.0) -> FloatArray:
    """The (7,) oriented box (schema.OBB_FIELDS) of the smallest rotated rectangle around
    (N, 2) pixel points, in the canonical form: w >= h, angle in [0, pi)."""
    (cu, cv), _, _ = rect = cv2.minAreaRect(np.asarray(pixels, dtype=np.float32))
    corners = cv2.boxPoints(rect).astype(np.float64)
    # The side vectors from corner 0, whatever OpenCV's own angle convention is.
    a, b = corners[1] - corners[0], corners[3] - corners[0]
    long_side, short_side = (a, b) if np.hypot(*a) >= np.hypot(*b) else (b, a)
    angle = math.atan2(long_side[1], long_side[0]) % math.pi
    if angle >= math.pi - 1e-9:  # the float modulo can round up to pi itself
        angle = 0.0
    return np.array([float(class_id), cu / width, cv / height, np.hypot(*long_side) / width,
                     np.hypot(*short_side) / width, angle, confidence])


def obb_from_points(points: FloatArray, intrinsics: FloatArray, cam_to_world: FloatArray,
                    width: int, height: int, class_id: int) -> FloatArray:
    """The (7,) oriented grasp box of the projection of world `points`: NO_OBB where the
    axis-aligned box (box_from_points) is NO_BOX, i.e. out of view or behind the camera.
    Unlike that box it is not clipped to the image: a rotated rectangle cut by the image
    edge is no rectangle."""
    visible = _visible_pixels(points, intrinsics, cam_to_world, width, height)
    if visible is None:
        return np.array(NO_OBB)
    return obb_from_pixels(visible[0], width, height, class_id)


def obb_corners(obb: FloatArray, width: int, height: int) -> FloatArray:
    """(4, 2) pixel corners of a (7,) oriented box, in order around the rectangle."""
    cu, cv = obb[1] * width, obb[2] * height
    w, h, angle = obb[3] * width, obb[4] * width, obb[5]
    along = np.array([math.cos(angle), math.sin(angle)]) * w / 2
    across = np.array([-math.sin(angle), math.cos(angle)]) * h / 2
    centre = np.array([cu, cv])
    return np.stack([centre - along - across, centre + along - across,
                     centre + along + across, centre - along + across])


def obb_to_box(obb: FloatArray, width: int, height: int) -> FloatArray:
    """The (6,) axis-aligned box around a (7,) oriented one, clipped to the image (what a
    consumer of /observations/grasp_box expects); NO_BOX for NO_OBB."""
    if obb[6] == 0:
        return np.array(NO_BOX)
    corners = obb_corners(obb, width, height)
    u0, v0 = np.clip(corners.min(axis=0), 0, [width, height])
    u1, v1 = np.clip(corners.max(axis=0), 0, [width, height])
    if u1 - u0 < 1.0 or v1 - v0 < 1.0:
        return np.array(NO_BOX)
    return np.array([obb[0], (u0 + u1) / 2 / width, (v0 + v1) / 2 / height,
                     (u1 - u0) / width, (v1 - v0) / height, obb[6]])
