"""Grasp boxes drawn on camera images: the dashboard feed, rollout videos, the docs' figures."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from robograsp.tasks.grasp_box import obb_corners

HIGHLIGHT = (255, 60, 60)
OTHER = (80, 200, 255)


def draw_boxes(image: np.ndarray, boxes: np.ndarray, class_names: Sequence[str],
               highlight: int | None = None, confidence: bool = False) -> np.ndarray:
    """A copy of `image` (H, W, 3 RGB) with each box (K, 6) with confidence > 0 drawn;
    the box of class `highlight` is drawn thick; labels carry the confidence if asked."""
    out = np.ascontiguousarray(image).copy()
    h, w = out.shape[:2]
    for box in np.atleast_2d(boxes):
        cls, cx, cy, bw, bh, conf = (float(v) for v in box)
        if conf <= 0:
            continue
        x0, y0 = int((cx - bw / 2) * w), int((cy - bh / 2) * h)
        x1, y1 = int((cx + bw / 2) * w), int((cy + bh / 2) * h)
        is_target = highlight is not None and int(cls) == highlight
        colour = HIGHLIGHT if is_target else OTHER
        cv2.rectangle(out, (x0, y0), (x1, y1), colour, 2 if is_target else 1)
        if (is_target or confidence) and 0 <= int(cls) < len(class_names):
            text = class_names[int(cls)] + (f" {conf:.2f}" if confidence else "")
            cv2.putText(out, text, (x0, max(10, y0 - 4)),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.35, colour, 1, cv2.LINE_AA)
    return out


def draw_obbs(image: np.ndarray, obbs: np.ndarray, class_names: Sequence[str],
              highlight: int | None = None, confidence: bool = False) -> np.ndarray:
    """As `draw_boxes`, for oriented boxes (K, 7) (schema.OBB_FIELDS): each drawn as its
    rotated rectangle, so the operator sees which way a turned cup's handle points."""
    out = np.ascontiguousarray(image).copy()
    h, w = out.shape[:2]
    for obb in np.atleast_2d(obbs):
        cls, conf = int(obb[0]), float(obb[6])
        if conf <= 0:
            continue
        corners = np.round(obb_corners(np.asarray(obb, np.float64), w, h)).astype(np.int32)
        is_target = highlight is not None and cls == highlight
        colour = HIGHLIGHT if is_target else OTHER
        cv2.polylines(out, [corners], True, colour, 2 if is_target else 1)
        if (is_target or confidence) and 0 <= cls < len(class_names):
            text = class_names[cls] + (f" {conf:.2f}" if confidence else "")
            x0, y0 = int(corners[:, 0].min()), int(corners[:, 1].min())
            cv2.putText(out, text, (x0, max(10, y0 - 4)),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.35, colour, 1, cv2.LINE_AA)
    return out
