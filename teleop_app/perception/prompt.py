"""The mapping from a click or drag on the dashboard's 3D canvas to pixels of the front
camera image, for the operator's prompt box (`robograsp.prompt.PromptBox`).

The feed is drawn in the 3D scene as a plane (`FeedPlane`) with a fixed size per pixel;
a screen point becomes a ray from the viewer's camera (OpenCV convention: +x right,
+y down, +z forward, vertical fov), and the ray's hit on the plane becomes (u, v) pixels.
A click event carries its ray already; a drag (rect-select) carries only its two screen
corners, which go through `ray_from_screen`.

Pixel coordinates: (u, v) with (0, 0) the top-left corner of the top-left pixel, u to
the right, v down, in pixels of the camera image (W x H); a box is (x0, y0, x1, y1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The prompt type itself lives in the library: evaluation draws prompts the same way.
from robograsp.prompt import MIN_BOX_PX, PromptBox, PromptError  # noqa: F401


def box_at(boxes: np.ndarray, u: float, v: float, width: int, height: int) -> np.ndarray | None:
    """The detection (K, 6 normalised grasp boxes) whose box contains pixel (u, v); the
    smallest when several do; None when none does."""
    best, best_area = None, np.inf
    for box in np.atleast_2d(boxes):
        _, cx, cy, bw, bh, conf = (float(x) for x in box)
        if conf <= 0:
            continue
        x0, x1 = (cx - bw / 2) * width, (cx + bw / 2) * width
        y0, y1 = (cy - bh / 2) * height, (cy + bh / 2) * height
        if x0 <= u <= x1 and y0 <= v <= y1 and bw * bh < best_area:
            best, best_area = np.asarray(box), bw * bh
    return best


def prompt_at(boxes: np.ndarray, u: float, v: float, width: int,
              height: int) -> PromptBox | None:
    """The prompt a click or a headset's ray at pixel (u, v) sets: the detection under it
    (the smallest when several overlap), as the dashboard's Prompt panel and the headset
    both adopt one; None when no detection is there."""
    box = box_at(boxes, u, v, width, height)
    return None if box is None else PromptBox.from_grasp_box(box, width, height)


def _quat_matrix(wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(wxyz, dtype=np.float64) / np.linalg.norm(wxyz)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@dataclass(frozen=True)
class ViewCamera:
    """A viewer's camera: position [m] and orientation (wxyz, camera-to-world, OpenCV
    axes) in the world frame, vertical fov [rad], aspect = canvas width / height."""

    position: np.ndarray
    wxyz: np.ndarray
    fov: float
    aspect: float

    def ray(self, screen: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """The world ray (origin, unit direction) through screen point (sx, sy) in 0..1
        (0, 0 top-left)."""
        t = np.tan(self.fov / 2)
        d = np.array([(2 * screen[0] - 1) * t * self.aspect, (2 * screen[1] - 1) * t, 1.0])
        d = _quat_matrix(self.wxyz) @ d
        return np.asarray(self.position, np.float64), d / np.linalg.norm(d)

    def project(self, point: np.ndarray) -> tuple[float, float]:
        """The screen point (0..1) of a world point in front of the camera."""
        p = _quat_matrix(self.wxyz).T @ (np.asarray(point, np.float64) - self.position)
        if p[2] <= 0:
            raise PromptError("the point is behind the viewer's camera")
        t = np.tan(self.fov / 2)
        return ((p[0] / p[2] / (t * self.aspect) + 1) / 2, (p[1] / p[2] / t + 1) / 2)


@dataclass(frozen=True)
class FeedPlane:
    """The camera image drawn in the 3D scene: its centre [m] in the world, the world
    directions of the image's +u (right) and +v (down) axes, and metres per pixel."""

    center: np.ndarray
    right: np.ndarray
    down: np.ndarray
    metres_per_px: float
    width: int
    height: int

    @classmethod
    def from_pose(cls, center: np.ndarray, wxyz: np.ndarray, metres_per_px: float,
                  width: int, height: int) -> FeedPlane:
        """A plane drawn by viser's scene.add_image at `center` / `wxyz`: the image spans
        the local x (right) and y (down) axes, as in an OpenCV camera's frame."""
        r = _quat_matrix(np.asarray(wxyz, np.float64))
        return cls(np.asarray(center, np.float64), r[:, 0], r[:, 1], metres_per_px,
                   width, height)

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.right, self.down)
        return n / np.linalg.norm(n)

    def world(self, u: float, v: float) -> np.ndarray:
        """The world point of image pixel coordinate (u, v)."""
        s = self.metres_per_px
        return (np.asarray(self.center) + (u - self.width / 2) * s * np.asarray(self.right)
                + (v - self.height / 2) * s * np.asarray(self.down))

    def pixel(self, origin: np.ndarray, direction: np.ndarray) -> tuple[float, float] | None:
        """(u, v) where the ray hits the plane (may lie outside the image), or None when
        it runs parallel to the plane or away from it."""
        n = self.normal
        denom = float(np.dot(direction, n))
        if abs(denom) < 1e-9:
            return None
        t = float(np.dot(np.asarray(self.center) - origin, n)) / denom
        if t <= 0:
            return None
        rel = np.asarray(origin) + t * np.asarray(direction) - np.asarray(self.center)
        s = self.metres_per_px
        return (float(np.dot(rel, self.right)) / s + self.width / 2,
                float(np.dot(rel, self.down)) / s + self.height / 2)
