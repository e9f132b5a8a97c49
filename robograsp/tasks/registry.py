"""Task lookup by name: the one list of tasks the CLI, the app and the evaluator share."""

from __future__ import annotations

from robograsp.errors import TaskError, unknown_choice
from robograsp.tasks.pick_big import PICK_BIG, PICK_BIG_CONFUSERS
from robograsp.tasks.pick_cup import PICK_CUP, PICK_CUP_YAW
from robograsp.tasks.pick_goods import PICK_GOODS, PICK_GOODS_SHUFFLED
from robograsp.tasks.spec import TaskSpec

# The paper's three tasks, then the variants where the grasp box must carry the target.
TASKS: dict[str, TaskSpec] = {t.name: t for t in (PICK_BIG, PICK_CUP, PICK_GOODS,
                                                  PICK_BIG_CONFUSERS, PICK_GOODS_SHUFFLED,
                                                  PICK_CUP_YAW)}
TASK_NAMES: tuple[str, ...] = tuple(TASKS)


def get_task(name: str) -> TaskSpec:
    if name not in TASKS:
        raise TaskError(unknown_choice("task", name, list(TASKS)))
    return TASKS[name]


def grasp_strategy(class_name: str) -> str:
    """How an object of grasp-box class `class_name` is grasped (objects.GRASP_STRATEGIES):
    a property of the class, as a lab's label set would state it, so a policy can share
    what it learnt about one handled mug with another mug it saw in few demos."""
    for task in TASKS.values():
        for obj in task.objects:
            if obj.name == class_name:
                return obj.strategy
    known = sorted({o.name for t in TASKS.values() for o in t.objects})
    raise TaskError(f"grasp-box class {class_name!r} has no grasp strategy: it is not an "
                    f"object of any task ({', '.join(known)})")
