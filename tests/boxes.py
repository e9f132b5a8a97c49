"""Grasp-box geometry the detector tests compare with."""

from __future__ import annotations

import numpy as np


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two grasp boxes (class, cx, cy, w, h, confidence), normalised coordinates."""
    (ax0, ay0), (ax1, ay1) = a[1:3] - a[3:5] / 2, a[1:3] + a[3:5] / 2
    (bx0, by0), (bx1, by1) = b[1:3] - b[3:5] / 2, b[1:3] + b[3:5] / 2
    inter = max(0.0, min(ax1, bx1) - max(ax0, bx0)) * max(0.0, min(ay1, by1) - max(ay0, by0))
    union = a[3] * a[4] + b[3] * b[4] - inter
    return float(inter / union) if union > 0 else 0.0
