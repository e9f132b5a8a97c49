"""Per-step policy inputs, computed the same way in training and at run time.

One place turns what a robot reports (camera images, end-effector pose, gripper, a grasp
box) into model inputs, so that a policy sees on the arm exactly what it saw in training.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import torch

from robograsp.data.schema import GRASP_BOX_FIELDS, OBB_FIELDS
from robograsp.tasks.objects import GRASP_STRATEGIES

LOW_DIM_FIELDS = ("ee_x", "ee_y", "ee_z", "gripper")
BOX_GEOMETRY = ("cx", "cy", "w", "h")


def low_dim(ee_pose: np.ndarray, gripper: np.ndarray | float) -> np.ndarray:
    """(…, 4) float32: tool position [m] and gripper closure, per LOW_DIM_FIELDS."""
    ee = np.asarray(ee_pose, dtype=np.float64)
    g = np.asarray(gripper, dtype=np.float64).reshape(*ee.shape[:-1], 1)
    return np.concatenate([ee[..., :3], g], axis=-1).astype(np.float32)


def resize_image(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) uint8 -> (3, h, w) uint8 with area interpolation (no aliasing)."""
    h, w = size
    if rgb.shape[:2] != (h, w):
        rgb = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(rgb.transpose(2, 0, 1))


def box_feature_dim(n_classes: int, angle: bool = False, grasp_type: bool = False) -> int:
    """One-hot class, cx, cy, w, h and a presence flag; with `angle`, the two orientation
    features of `box_orientation` after them; with `grasp_type`, a one-hot of the class's
    grasp strategy (GRASP_STRATEGIES) last."""
    return (n_classes + len(BOX_GEOMETRY) + 1 + (len(BOX_ORIENTATION) if angle else 0)
            + (len(GRASP_STRATEGIES) if grasp_type else 0))


BOX_ORIENTATION = ("elongation_cos2a", "elongation_sin2a")


def box_orientation(obbs: np.ndarray) -> np.ndarray:
    """(…, 7) oriented boxes (OBB_FIELDS) -> (…, 2) float32: e·cos 2θ, e·sin 2θ, with
    e = (w - h) / (w + h) the box's elongation.

    2θ because an oriented box is the same box turned by π (the schema keeps θ in [0, π));
    the elongation weight because a square box has no direction: its angle is whatever the
    fit happened to give, and the feature goes to 0 smoothly as a box becomes square rather
    than jumping between two readings of the same box. No box (confidence <= 0) is 0."""
    obbs = np.asarray(obbs, dtype=np.float64)
    assert obbs.shape[-1] == len(OBB_FIELDS)
    w, h, theta = obbs[..., 3], obbs[..., 4], obbs[..., 5]
    total = w + h
    e = np.divide(np.abs(w - h), total, out=np.zeros_like(total), where=total > 0)
    e = np.where(obbs[..., 6] > 0, e, 0.0)
    return np.stack([e * np.cos(2 * theta), e * np.sin(2 * theta)], axis=-1).astype(np.float32)


def box_features(boxes: np.ndarray, class_index: Sequence[int], n_classes: int,
                 obbs: np.ndarray | None = None,
                 strategies: Sequence[int] | None = None) -> np.ndarray:
    """(…, 6) grasp boxes (GRASP_BOX_FIELDS, class ids in the episode's class_names) ->
    (…, box_feature_dim) float32. `class_index[i]` is the policy vocabulary index of the
    episode's class i. A box with confidence <= 0 ("no box") becomes all zeros.

    obbs: (…, 7) the oriented boxes the axis-aligned ones are drawn around (an oriented
    detector's, or the twin's), for a policy that reads the box's angle: their
    `box_orientation` is appended (0 where a step has a box but no oriented one, e.g. an
    operator's prompt, which is drawn axis-aligned).

    strategies: for a policy that reads grasp types, `strategies[v]` is the index in
    GRASP_STRATEGIES of vocabulary class v; the box's strategy one-hot is appended."""
    boxes = np.asarray(boxes, dtype=np.float64)
    assert boxes.shape[-1] == len(GRASP_BOX_FIELDS)
    angle = obbs is not None
    grasp_type = strategies is not None
    if grasp_type and len(strategies) != n_classes:
        raise ValueError(f"{len(strategies)} grasp strategies for {n_classes} classes")
    out = np.zeros((*boxes.shape[:-1], box_feature_dim(n_classes, angle, grasp_type)),
                   dtype=np.float32)
    present = boxes[..., 5] > 0
    lut = np.asarray(class_index, dtype=np.int64)
    cls = np.clip(boxes[..., 0].round().astype(np.int64), 0, len(lut) - 1)
    vocab = lut[cls]
    flat_out = out.reshape(-1, out.shape[-1])
    flat_present = present.reshape(-1)
    rows = np.nonzero(flat_present)[0]
    flat_out[rows, vocab.reshape(-1)[rows]] = 1.0
    geom = np.clip(boxes[..., 1:5], 0.0, 1.0).reshape(-1, 4)
    flat_out[rows, n_classes:n_classes + 4] = geom[rows]
    flat_out[rows, n_classes + 4] = 1.0
    if obbs is not None:
        if np.shape(obbs)[:-1] != boxes.shape[:-1]:
            raise ValueError(f"oriented boxes {np.shape(obbs)} do not match the boxes "
                             f"{boxes.shape}")
        orient = box_orientation(obbs).reshape(-1, len(BOX_ORIENTATION))
        flat_out[rows, n_classes + 5:n_classes + 5 + len(BOX_ORIENTATION)] = orient[rows]
    if grasp_type:
        start = out.shape[-1] - len(GRASP_STRATEGIES)
        strategy = np.asarray(strategies, dtype=np.int64)[vocab.reshape(-1)[rows]]
        flat_out[rows, start + strategy] = 1.0
    return out


def random_crop(images: torch.Tensor, crop: tuple[int, int],
                generator: torch.Generator) -> torch.Tensor:
    """(B, T, C, H, W) -> (B, T, C, h, w): one random window per sample, the same for all
    of its T steps (a camera does not jump between consecutive observations)."""
    b, _, _, h_in, w_in = images.shape
    h, w = crop
    ys = torch.randint(0, h_in - h + 1, (b,), generator=generator).tolist()
    xs = torch.randint(0, w_in - w + 1, (b,), generator=generator).tolist()
    return torch.stack([images[i, :, :, y:y + h, x:x + w] for i, (y, x) in
                        enumerate(zip(ys, xs))])


def center_crop(images: torch.Tensor, crop: tuple[int, int]) -> torch.Tensor:
    h_in, w_in = images.shape[-2:]
    h, w = crop
    y, x = (h_in - h) // 2, (w_in - w) // 2
    return images[..., y:y + h, x:x + w]
