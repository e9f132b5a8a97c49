"""What the operator sees drawn on the front camera, on the dashboard and in the headset:
the live detector's boxes with confidences (the best one thick) or, without a detector,
the twin's ground-truth boxes; then the operator's prompt box (magenta)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from robograsp.detection.draw import draw_boxes
from robograsp.prompt import PromptBox
from robograsp.sim.observe import Observation
from teleop_app.perception.live_detector import LiveBoxes

PROMPT_COLOUR = (255, 0, 255)


def draw_prompt(image: np.ndarray, prompt: PromptBox | None) -> np.ndarray:
    """A copy of `image` with the prompt box drawn (magenta), scaled to the image size."""
    if prompt is None:
        return image
    out = np.ascontiguousarray(image).copy()
    sx, sy = out.shape[1] / prompt.width, out.shape[0] / prompt.height
    x0, y0, x1, y1 = prompt.x0 * sx, prompt.y0 * sy, prompt.x1 * sx, prompt.y1 * sy
    cv2.rectangle(out, (round(x0), round(y0)), (round(x1) - 1, round(y1) - 1), PROMPT_COLOUR, 2)
    return out


def draw_detections(image: np.ndarray, snapshot: Observation, live: LiveBoxes | None,
                    names: Sequence[str]) -> np.ndarray:
    """The detector's boxes (with confidences), or the twin's ground truth without one."""
    if live is not None:
        return draw_boxes(image, live.boxes, names,
                          highlight=int(live.best[0]) if live.best[5] > 0 else None,
                          confidence=True)
    return draw_boxes(image, snapshot.object_boxes, names, highlight=int(snapshot.grasp_box[0]))


def annotate_front(image: np.ndarray, snapshot: Observation, live: LiveBoxes | None,
                   names: Sequence[str], prompt: PromptBox | None) -> np.ndarray:
    return draw_prompt(draw_detections(image, snapshot, live, names), prompt)


def camera_views(snapshot: Observation, live: LiveBoxes | None, names: Sequence[str],
                 prompt: PromptBox | None) -> dict[str, np.ndarray]:
    """Every camera's image as the operator should see it (the front one annotated)."""
    views = dict(snapshot.images)
    if "front" in views:
        views["front"] = annotate_front(views["front"], snapshot, live, names, prompt)
    return views
