"""What the operator sees drawn on the front camera, on the dashboard and in the headset:
the live detector's boxes with confidences (the best one thick; rotated from an oriented
detector) or, without a detector, the twin's ground-truth boxes (rotated in a wrist-yaw
task); then the operator's prompt box (magenta); and during a policy run the policy's
plan: its predicted tool path projected into the camera, a dot per planned step, cyan
where it plans the gripper open and red where closed."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from robograsp.detection.draw import draw_boxes, draw_obbs
from robograsp.geometry import FloatArray
from robograsp.prompt import PromptBox
from robograsp.sim.observe import Observation
from robograsp.tasks.grasp_box import project_points
from teleop_app.perception.live_detector import LiveBoxes

PROMPT_COLOUR = (255, 0, 255)
PLAN_OPEN = (0, 220, 255)  # RGB: a planned step with the gripper open
PLAN_CLOSED = (255, 40, 40)  # ... and closed (command above one half)
PLAN_PATH = (255, 255, 255)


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
                    names: Sequence[str], oriented: bool = False) -> np.ndarray:
    """The detector's boxes (with confidences; an oriented detector's rotated), or the
    twin's ground truth without one; `oriented` (a wrist-yaw task, where the way a box
    turns is the way to turn the wrist): the ground truth's rotated boxes."""
    if live is not None and live.obbs is not None:
        return draw_obbs(image, live.obbs, names,
                         highlight=int(live.best[0]) if live.best[5] > 0 else None,
                         confidence=True)
    if live is not None:
        return draw_boxes(image, live.boxes, names,
                          highlight=int(live.best[0]) if live.best[5] > 0 else None,
                          confidence=True)
    if oriented:
        return draw_obbs(image, snapshot.object_obbs, names,
                         highlight=int(snapshot.grasp_obb[0]))
    return draw_boxes(image, snapshot.object_boxes, names, highlight=int(snapshot.grasp_box[0]))


def annotate_front(image: np.ndarray, snapshot: Observation, live: LiveBoxes | None,
                   names: Sequence[str], prompt: PromptBox | None,
                   oriented: bool = False) -> np.ndarray:
    return draw_prompt(draw_detections(image, snapshot, live, names, oriented), prompt)


def draw_plan(image: np.ndarray, plan: FloatArray | None, intrinsics: FloatArray,
              cam_to_world: FloatArray) -> np.ndarray:
    """A copy of `image` with a policy's plan drawn: `plan` (H, >= 4) rows of tool x, y, z
    [m, base frame] and gripper command, projected with the camera's intrinsics (3, 3) and
    camera-to-base pose (4, 4); steps behind the camera are left out."""
    if plan is None or len(plan) == 0:
        return image
    out = np.ascontiguousarray(image).copy()
    uv, depth = project_points(np.asarray(plan)[:, :3], intrinsics, cam_to_world)
    seen = [(int(round(u)), int(round(v)), float(g))
            for (u, v), d, g in zip(uv, depth, np.asarray(plan)[:, 3]) if d > 0]
    if len(seen) > 1:
        pts = np.array([(u, v) for u, v, _ in seen], np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [pts], False, PLAN_PATH, 1, cv2.LINE_AA)
    radius = max(2, out.shape[1] // 120)
    for u, v, g in seen:
        cv2.circle(out, (u, v), radius, PLAN_CLOSED if g > 0.5 else PLAN_OPEN, -1, cv2.LINE_AA)
    return out


def camera_views(snapshot: Observation, live: LiveBoxes | None, names: Sequence[str],
                 prompt: PromptBox | None, plan: FloatArray | None = None,
                 intrinsics: FloatArray | None = None,
                 oriented: bool = False) -> dict[str, np.ndarray]:
    """Every camera's image as the operator should see it (the front one annotated; the
    plan, when given, with the front camera's intrinsics; `oriented`: as draw_detections)."""
    views = dict(snapshot.images)
    if "front" in views:
        front = annotate_front(views["front"], snapshot, live, names, prompt, oriented)
        if plan is not None and intrinsics is not None and "front" in snapshot.extrinsics:
            front = draw_plan(front, plan, intrinsics, snapshot.extrinsics["front"])
        views["front"] = front
    return views
