"""Grasp boxes: a grasp region projected into a camera image.

A grasp box is (class_id, cx, cy, w, h, confidence) with the centre and size normalised by
the image width and height, the layout of /observations/grasp_box. Projection uses a pinhole
camera in MuJoCo's convention (the camera looks along its -z axis, y up, x right) and the
image convention (u right, v down, origin at the top-left corner of the top-left pixel).
"""

from __future__ import annotations

import numpy as np

from robograsp.data.schema import NO_BOX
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


def box_from_points(points: FloatArray, intrinsics: FloatArray, cam_to_world: FloatArray,
                    width: int, height: int, class_id: int) -> FloatArray:
    """The (6,) grasp box bounding the projection of `points`, clipped to the image.

    Confidence is 1 when the box is visible and NO_BOX when it is entirely out of view
    or any point is behind the camera.
    """
    pixels, depth = project_points(points, intrinsics, cam_to_world)
    if np.any(depth <= 0):
        return np.array(NO_BOX)
    u0, v0 = np.clip(pixels.min(axis=0), 0, [width, height])
    u1, v1 = np.clip(pixels.max(axis=0), 0, [width, height])
    if u1 - u0 < 1.0 or v1 - v0 < 1.0:
        return np.array(NO_BOX)
    return np.array([float(class_id), (u0 + u1) / 2 / width, (v0 + v1) / 2 / height,
                     (u1 - u0) / width, (v1 - v0) / height, 1.0])
