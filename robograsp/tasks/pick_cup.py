"""PickCup: one cup per episode, each with its own grasp strategy; four placement positions.

Grey mug (handle), blue plastic cup (wall: one finger inside, one outside), red paper cup
(diameter), and the few-shot pair: a second blue plastic cup grasped by its diameter and a
green mug grasped by its handle. Few-shot targets use the first 2 and 1 positions, as in the
paper's Table 1 (10 and 5 demos). Objects are never rotated.

PickCup-yaw (`pick_cup_yaw`, a variant): the same cups and placements, with each mug
turned to a random heading in [-90, 90] deg every episode (handle from base -y through +x,
away from the arm, to +y), so its handle faces a different way each time and the grasp
needs the wrist turned to match: the task's actions carry the wrist yaw
(`[x, y, z, yaw, gripper]`). The cylinder cups are not turned: they look and grasp the
same at any heading, so turning them would only move a grasp region that nothing in the
image shows.
"""

import math
from dataclasses import replace

from robograsp.actions import TOP_DOWN_YAW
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

PICK_CUP_YAW = replace(PICK_CUP, name="pick_cup_yaw", turned=("grey_mug", "green_mug"),
                       yaw_range=math.pi / 2, action_layout=TOP_DOWN_YAW)
