"""PickGoods: four retail items side by side at fixed positions; a prompt names the target.

The prompt is the target's grasp box, so the scene alone does not say what to pick: DP has
no way to know, RoboGrasp reads it from its grasp-box input. 100 demos per item.

PickGoods-shuffled (`pick_goods_shuffled`): the same items and slots, but the items are
permuted across the slots, all 24 orders, so which slot holds the asked-for item changes
from episode to episode. A memorised slot is right one time in four: only the prompt box
says where the item is, and a policy without it cannot beat 25 % but by luck.
"""

from itertools import permutations

from robograsp.tasks.objects import goods_box
from robograsp.tasks.spec import TargetSpec, TaskSpec

_NAMES = ("chocolate_bar", "biscuit_pack", "mnm_box", "tissue_pack")
_LAYOUT = ((0.50, -0.195), (0.50, -0.065), (0.50, 0.065), (0.50, 0.195))

_OBJECTS = (
    goods_box("chocolate_bar", (0.16, 0.062, 0.028), (0.45, 0.22, 0.12, 1.0), 0.10),
    goods_box("biscuit_pack", (0.11, 0.066, 0.05), (0.85, 0.30, 0.15, 1.0), 0.15),
    goods_box("mnm_box", (0.05, 0.045, 0.09), (0.95, 0.80, 0.10, 1.0), 0.10),
    goods_box("tissue_pack", (0.12, 0.082, 0.05), (0.92, 0.94, 0.97, 1.0), 0.06),
)

PICK_GOODS = TaskSpec(
    name="pick_goods",
    objects=_OBJECTS,
    targets=tuple(TargetSpec(n, _NAMES, (_LAYOUT,), 100, 1) for n in _NAMES),
    jitter=0.005,
    prompted=True,
)

# Layout k puts item i in slot order[k][i]: every item in every slot, 6 times each.
_SHUFFLED = tuple(tuple(_LAYOUT[slot] for slot in order)
                  for order in permutations(range(len(_LAYOUT))))

PICK_GOODS_SHUFFLED = TaskSpec(
    name="pick_goods_shuffled",
    objects=_OBJECTS,
    targets=tuple(TargetSpec(n, _NAMES, _SHUFFLED, 100, len(_SHUFFLED)) for n in _NAMES),
    jitter=0.005,
    prompted=True,
)
