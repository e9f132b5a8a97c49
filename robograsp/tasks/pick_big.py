"""PickBig: two blocks identical but for size; pick the bigger one across its body.

Eight placement configurations of the pair, as in the paper (600 demos, 75 per placement).

PickBig-confusers (`pick_big_confusers`): what made the paper's DP fail on the real robot.
The two blocks differ by 17 % in side instead of 43 %, two wooden distractors of the same
colour family (a cylinder and a slab) stand beside them, the four are spread over the
workspace in 24 layouts (the big block in every region), and every episode draws its own
lighting, table colour and object tints. The expert still picks the big block.
"""

import numpy as np

from robograsp.tasks.objects import block, cylinder, goods_box
from robograsp.tasks.spec import TargetSpec, TaskSpec

_WOOD = (0.80, 0.55, 0.30, 1.0)

# (big, small) positions; both sides and both depths so neither size nor side gives it away.
_LAYOUTS = (
    ((0.45, -0.12), (0.45, 0.12)),
    ((0.45, 0.12), (0.45, -0.12)),
    ((0.58, -0.10), (0.42, 0.10)),
    ((0.42, 0.10), (0.58, -0.10)),
    ((0.55, 0.00), (0.40, -0.15)),
    ((0.40, -0.15), (0.55, 0.00)),
    ((0.50, 0.18), (0.50, -0.02)),
    ((0.50, -0.02), (0.50, 0.18)),
)

PICK_BIG = TaskSpec(
    name="pick_big",
    objects=(block("big_block", 0.06, _WOOD), block("small_block", 0.042, _WOOD)),
    targets=(TargetSpec("big_block", ("big_block", "small_block"), _LAYOUTS, 600, 8),),
)


def _spread_layouts(n: int, count: int, seed: int, min_gap: float) -> tuple:
    """`count` layouts of `n` objects over the workspace, each pair of centres at least
    `min_gap` [m] apart (room for the open fingers); drawn once, from a fixed seed, so
    the task is the same data on every machine."""
    rng = np.random.default_rng(seed)
    layouts = []
    while len(layouts) < count:
        pts = np.column_stack([rng.uniform(0.41, 0.59, n), rng.uniform(-0.17, 0.17, n)])
        gaps = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(n)
        if gaps.min() >= min_gap:
            layouts.append(tuple((round(float(x), 3), round(float(y), 3)) for x, y in pts))
    return tuple(layouts)


_CONFUSER_LAYOUTS = _spread_layouts(4, 24, seed=19, min_gap=0.11)

PICK_BIG_CONFUSERS = TaskSpec(
    name="pick_big_confusers",
    objects=(block("big_block", 0.056, _WOOD),
             block("small_block", 0.048, _WOOD),
             cylinder("wood_cylinder", 0.025, 0.055, (0.74, 0.50, 0.28, 1.0)),
             goods_box("wood_slab", (0.075, 0.05, 0.028), (0.83, 0.60, 0.36, 1.0), 0.08)),
    targets=(TargetSpec("big_block", ("big_block", "small_block", "wood_cylinder",
                                      "wood_slab"), _CONFUSER_LAYOUTS, 600, 24),),
    appearance=0.4,
)
