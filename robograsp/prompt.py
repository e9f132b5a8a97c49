"""Prompt boxes: the operator's grasp-box prompt in exact image pixels, and an operator's
drawing of one, simulated.

`PromptBox` is the one prompt type: the dashboard's Prompt panel makes one from a drag
(`from_corners`) or a clicked detection (`from_grasp_box`), and the episode and the policy
get its `grasp_box()`. `draw_like_an_operator` makes the box an operator would drag around
an item (loose and off-centre, never the exact ground-truth box) through the same
`from_corners`, so evaluation and scripted demos of prompted tasks are prompted the way
the deployed app is.

Pixel coordinates: (u, v) with (0, 0) the top-left corner of the top-left pixel, u to
the right, v down, in pixels of the camera image (W x H); a box is (x0, y0, x1, y1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robograsp.errors import RoboGraspError

MIN_BOX_PX = 2  # a drag smaller than this is a click, not a box


class PromptError(RoboGraspError):
    """A prompt box is empty, outside the image, or names an unknown class."""


@dataclass(frozen=True)
class PromptBox:
    """A prompt in image pixels (x0 < x1 <= width, y0 < y1 <= height) of class `cls`
    (an index into the task's class names); `source` is "drawn" or "detection"."""

    x0: float
    y0: float
    x1: float
    y1: float
    cls: int
    width: int
    height: int
    source: str = "drawn"

    def __post_init__(self) -> None:
        if not (0 <= self.x0 < self.x1 <= self.width and 0 <= self.y0 < self.y1 <= self.height):
            raise PromptError(f"prompt box ({self.x0:.1f}, {self.y0:.1f}, {self.x1:.1f}, "
                              f"{self.y1:.1f}) px is empty or outside the "
                              f"{self.width}x{self.height} image")

    @classmethod
    def from_corners(cls, a: tuple[float, float], b: tuple[float, float], label: int,
                     width: int, height: int, source: str = "drawn") -> PromptBox:
        """The box spanned by two corners, clipped to the image."""
        if not np.all(np.isfinite([*a, *b])):
            # A hostile or broken client's NaN would pass every comparison below and reach
            # the policy as its prompt.
            raise PromptError(f"prompt box corners must be finite numbers, got {a}, {b}")
        x0, x1 = sorted((float(np.clip(a[0], 0, width)), float(np.clip(b[0], 0, width))))
        y0, y1 = sorted((float(np.clip(a[1], 0, height)), float(np.clip(b[1], 0, height))))
        if x1 - x0 < MIN_BOX_PX or y1 - y0 < MIN_BOX_PX:
            raise PromptError(f"prompt box {x1 - x0:.0f}x{y1 - y0:.0f} px is too small "
                              f"(drag at least {MIN_BOX_PX} px each way, on the image)")
        return cls(x0, y0, x1, y1, label, width, height, source)

    @classmethod
    def from_grasp_box(cls, box: np.ndarray, width: int, height: int,
                       source: str = "detection") -> PromptBox:
        """From a normalised grasp box (cls, cx, cy, w, h, conf)."""
        c, cx, cy, bw, bh = (float(v) for v in np.asarray(box)[:5])
        return cls(max(0.0, (cx - bw / 2) * width), max(0.0, (cy - bh / 2) * height),
                   min(float(width), (cx + bw / 2) * width),
                   min(float(height), (cy + bh / 2) * height), int(c), width, height, source)

    def grasp_box(self) -> tuple[float, ...]:
        """The normalised grasp box (cls, cx, cy, w, h, 1.0) of the episode schema."""
        w, h = self.width, self.height
        return (float(self.cls), (self.x0 + self.x1) / 2 / w, (self.y0 + self.y1) / 2 / h,
                (self.x1 - self.x0) / w, (self.y1 - self.y0) / h, 1.0)

    def pixels(self) -> tuple[int, int, int, int]:
        return (round(self.x0), round(self.y0), round(self.x1), round(self.y1))

    def to_json(self) -> dict[str, object]:
        return {"box_px": [round(v, 2) for v in (self.x0, self.y0, self.x1, self.y1)],
                "class": self.cls, "image_size": [self.width, self.height],
                "source": self.source,
                "grasp_box": [round(v, 5) for v in self.grasp_box()]}



# An operator's drag around an item, measured against the item's true box (fractions of
# its width / height): each side lands 3-30 % outside the true edge (loose), and the whole
# box sits up to 12 % off-centre. Any drawing in this range still contains the item's
# centre and no other PickGoods item's (their boxes are >= 40 % of a width apart).
LOOSE = (0.03, 0.30)
OFF_CENTRE = 0.12


def draw_like_an_operator(true_box: np.ndarray, label: int, width: int, height: int,
                          rng: np.random.Generator) -> PromptBox:
    """The prompt an operator would drag around the object whose normalised grasp box
    (cls, cx, cy, w, h, conf) is `true_box`, of class `label`, on a W x H image."""
    _, cx, cy, bw, bh = (float(v) for v in np.asarray(true_box)[:5])
    if bw <= 0 or bh <= 0:
        raise PromptError("the item is not in view: nothing to draw a prompt around")
    cx += rng.uniform(-OFF_CENTRE, OFF_CENTRE) * bw
    cy += rng.uniform(-OFF_CENTRE, OFF_CENTRE) * bh
    left, right, top, bottom = rng.uniform(*LOOSE, size=4)
    a = ((cx - bw * (0.5 + left)) * width, (cy - bh * (0.5 + top)) * height)
    b = ((cx + bw * (0.5 + right)) * width, (cy + bh * (0.5 + bottom)) * height)
    return PromptBox.from_corners(a, b, label, width, height, source="drawn")
