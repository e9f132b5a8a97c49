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
