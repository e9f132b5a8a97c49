"""PickCup: one cup per episode, each with its own grasp strategy; four placement positions.

Grey mug (handle), blue plastic cup (wall: one finger inside, one outside), red paper cup
(diameter), and the few-shot pair: a second blue plastic cup grasped by its diameter and a
green mug grasped by its handle. Few-shot targets use the first 2 and 1 positions, as in the
paper's Table 1 (10 and 5 demos). Objects are never rotated.
"""

from robograsp.tasks.objects import diameter_cup, mug, wall_cup
from robograsp.tasks.spec import TargetSpec, TaskSpec

_POSITIONS = ((0.45, -0.14), (0.45, 0.10), (0.58, -0.10), (0.58, 0.12))


def _target(name: str, n_positions: int, demos: int) -> TargetSpec:
    layouts = tuple((p,) for p in _POSITIONS[:n_positions])
    return TargetSpec(name, (name,), layouts, demos, n_positions)


PICK_CUP = TaskSpec(
    name="pick_cup",
    objects=(
        mug("grey_mug", 0.040, 0.095, (0.55, 0.55, 0.57, 1.0)),
        wall_cup("blue_plastic_cup", 0.042, 0.10, (0.15, 0.35, 0.85, 1.0)),
        diameter_cup("red_paper_cup", 0.036, 0.095, (0.85, 0.12, 0.12, 1.0)),
        diameter_cup("blue_plastic_cup_fewshot", 0.033, 0.085, (0.35, 0.65, 0.95, 1.0)),
        mug("green_mug", 0.037, 0.09, (0.20, 0.65, 0.30, 1.0)),
    ),
    targets=(
        _target("grey_mug", 4, 100),
        _target("blue_plastic_cup", 4, 100),
        _target("red_paper_cup", 4, 100),
        _target("blue_plastic_cup_fewshot", 2, 10),
        _target("green_mug", 1, 5),
    ),
)
