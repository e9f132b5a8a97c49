"""The task contract: which objects a task has, where they go, and what counts as success.

A task is data, not code: the twin builds its scene from a TaskSpec, the expert aims at its
grasp regions, and `robograsp.tasks.metrics` scores it. The three paper tasks are instances
(pick_big.py, pick_cup.py, pick_goods.py); `registry.py` looks them up by name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robograsp.errors import TaskError, unknown_choice
from robograsp.tasks.objects import ObjectSpec

# Task success, used everywhere (collection, evaluation, the dashboard): the target's origin
# rises at least LIFT_HEIGHT above where it started and stays there for HOLD_TIME.
LIFT_HEIGHT = 0.10  # [m]
HOLD_TIME = 1.0  # [s]


@dataclass(frozen=True)
class Placement:
    """Where each present object starts: name -> (x, y) [m] in the base frame, on the table."""

    index: int
    positions: dict[str, tuple[float, float]]


@dataclass(frozen=True)
class TargetSpec:
    """One target of a task.

    name: the object to pick (and its class name).
    present: every object in the scene while this is the target (the target included).
    layouts: per placement, (x, y) of each object in `present` order.
    paper_demos / paper_positions: the paper's data proportions (Table 1), for `reproduce`.
    """

    name: str
    present: tuple[str, ...]
    layouts: tuple[tuple[tuple[float, float], ...], ...]
    paper_demos: int
    paper_positions: int

    def __post_init__(self) -> None:
        if self.name not in self.present:
            raise TaskError(f"target {self.name!r} must be one of its present objects")
        for i, layout in enumerate(self.layouts):
            if len(layout) != len(self.present):
                raise TaskError(f"target {self.name!r} layout {i}: {len(layout)} positions for "
                                f"{len(self.present)} objects")


@dataclass(frozen=True)
class TaskSpec:
    """A task: its objects, targets and placement sets.

    jitter: half-width [m] of the uniform noise added to every placement position.
    prompted: the target is given by a prompt (its grasp box), not implied by the scene.
    """

    name: str
    objects: tuple[ObjectSpec, ...]
    targets: tuple[TargetSpec, ...]
    jitter: float = 0.01
    prompted: bool = False

    @property
    def class_names(self) -> tuple[str, ...]:
        """Grasp-box class names; a class id is an index into this tuple."""
        return tuple(o.name for o in self.objects)

    @property
    def target_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.targets)

    def object(self, name: str) -> ObjectSpec:
        for o in self.objects:
            if o.name == name:
                return o
        raise TaskError(unknown_choice(f"object of task {self.name}", name, self.class_names))

    def target(self, name: str | None) -> TargetSpec:
        """The named target, or the first one when `name` is None."""
        if name is None:
            return self.targets[0]
        for t in self.targets:
            if t.name == name:
                return t
        raise TaskError(unknown_choice(f"target of task {self.name}", name, self.target_names))

    def placement(self, target: str | None, index: int | None,
                  rng: np.random.Generator) -> Placement:
        """Placement `index` of a target (drawn from `rng` when None), with seeded jitter."""
        spec = self.target(target)
        n = len(spec.layouts)
        if index is None:
            index = int(rng.integers(n))
        if not 0 <= index < n:
            raise TaskError(f"placement {index} of {self.name}/{spec.name} out of range; "
                            f"valid: 0..{n - 1}")
        positions = {}
        for obj, (x, y) in zip(spec.present, spec.layouts[index]):
            dx, dy = rng.uniform(-self.jitter, self.jitter, size=2)
            positions[obj] = (x + float(dx), y + float(dy))
        return Placement(index=index, positions=positions)
