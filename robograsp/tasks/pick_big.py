"""PickBig: two blocks identical but for size; pick the bigger one across its body.

Eight placement configurations of the pair, as in the paper (600 demos, 75 per placement).
"""

from robograsp.tasks.objects import block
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
