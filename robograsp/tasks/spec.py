"""The task contract: which objects a task has, where they go, and what counts as success.

A task is data, not code: the twin builds its scene from a TaskSpec, the expert aims at its
grasp regions, and `robograsp.tasks.metrics` scores it. The three paper tasks are instances
(pick_big.py, pick_cup.py, pick_goods.py); `registry.py` looks them up by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from robograsp.actions import TOP_DOWN, check_layout
from robograsp.errors import TaskError, unknown_choice
from robograsp.tasks.objects import ObjectSpec

# Task success, used everywhere (collection, evaluation, the dashboard): the target's origin
# rises at least LIFT_HEIGHT above where it started and stays there for HOLD_TIME.
LIFT_HEIGHT = 0.10  # [m]
HOLD_TIME = 1.0  # [s]

PLACEMENT_SPLITS = ("seen", "held-out")
# Held-out placements: a paper layout shifted as a whole (so objects keep their spacing) by
# an offset whose larger component lies in [2 * jitter + HELD_OUT_MARGIN,
# + HELD_OUT_SPREAD], and kept only if every object's centre stays that far (per axis)
# from every position the same object has in any demo layout of the task: no demo, whose
# positions are a layout +- jitter, comes within HELD_OUT_MARGIN of a held-out scene.
HELD_OUT_MARGIN = 0.005  # [m]
HELD_OUT_SPREAD = 0.02  # [m]
# The table region every held-out object centre stays in (base frame, [m]): the span of
# the paper layouts, where the arm reaches top-down and the front camera sees the table.
HELD_OUT_WORKSPACE = ((0.38, 0.62), (-0.23, 0.23))
_HELD_OUT_TRIES = 1000


@dataclass(frozen=True)
class Appearance:
    """How one episode's scene looks, for tasks that randomise it (`TaskSpec.appearance`):
    light: factor on every light's brightness; table: the table's RGB; tints: object ->
    RGB factors on its colour. Drawn with the placement, from the same generator."""

    light: float
    table: tuple[float, float, float]
    tints: dict[str, tuple[float, float, float]]


@dataclass(frozen=True)
class Placement:
    """Where each present object starts: name -> (x, y) [m] in the base frame, on the table;
    for tasks that turn objects, name -> heading [rad] about z (absent: 0); and, for tasks
    that randomise it, how the scene looks."""

    index: int
    positions: dict[str, tuple[float, float]]
    split: str = "seen"  # "seen": a paper layout + jitter; "held-out": see held_out()
    appearance: Appearance | None = None
    yaws: dict[str, float] = field(default_factory=dict)

    def yaw(self, name: str) -> float:
        return self.yaws.get(name, 0.0)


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
    appearance: randomise lighting, table colour and object tints per episode (a range of
        +-appearance around the defaults: 0.4 = lights at 60-140 %); 0 keeps the scene
        as built.
    turned: objects placed at a uniform random heading in [-yaw_range, yaw_range] [rad]
        each episode (the others stand at heading 0).
    action_layout: the actions of this task's episodes and policies (robograsp/actions.py);
        a task that turns objects needs the wrist yaw.
    """

    name: str
    objects: tuple[ObjectSpec, ...]
    targets: tuple[TargetSpec, ...]
    jitter: float = 0.01
    prompted: bool = False
    appearance: float = 0.0
    turned: tuple[str, ...] = ()
    yaw_range: float = 0.0
    action_layout: tuple[str, ...] = TOP_DOWN

    def __post_init__(self) -> None:
        check_layout(self.action_layout, f"task {self.name}")
        names = {o.name for o in self.objects}
        unknown = [o for o in self.turned if o not in names]
        if unknown:
            raise TaskError(f"task {self.name}: turned objects {unknown} are not among its "
                            f"objects {sorted(names)}")
        if self.turned and not 0.0 < self.yaw_range <= np.pi / 2:
            raise TaskError(f"task {self.name}: yaw_range {self.yaw_range} must be in "
                            "(0, pi/2] when objects are turned")
        if self.turned and "yaw" not in self.action_layout:
            raise TaskError(f"task {self.name} turns objects but its action layout "
                            f"{list(self.action_layout)} has no wrist yaw")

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
        return Placement(index=index, positions=positions,
                         appearance=self._appearance(spec, rng), yaws=self._yaws(spec, rng))

    def _appearance(self, spec: TargetSpec, rng: np.random.Generator) -> Appearance | None:
        """Drawn after the positions, so tasks without it keep their draws unchanged."""
        a = self.appearance
        if a <= 0:
            return None
        grey = rng.uniform(0.25, 0.6)
        table = tuple(float(np.clip(grey * f, 0, 1)) for f in rng.uniform(0.85, 1.15, 3))
        return Appearance(light=float(rng.uniform(1 - a, 1 + a)), table=table,  # type: ignore[arg-type]
                          tints={o: tuple(float(v) for v in rng.uniform(1 - a / 2, 1 + a / 2, 3))
                                 for o in spec.present})

    def _yaws(self, spec: TargetSpec, rng: np.random.Generator) -> dict[str, float]:
        """Drawn last, so tasks that turn nothing keep their draws unchanged."""
        return {o: float(rng.uniform(-self.yaw_range, self.yaw_range))
                for o in spec.present if o in self.turned}

    def demo_positions(self, obj: str) -> np.ndarray:
        """(n, 2): every layout position object `obj` has in any target of the task."""
        xy = [pos for t in self.targets for layout in t.layouts
              for o, pos in zip(t.present, layout) if o == obj]
        return np.array(xy, dtype=np.float64).reshape(-1, 2)

    def held_out(self, target: str | None, rng: np.random.Generator) -> Placement:
        """A placement in a region no demo used (see HELD_OUT_MARGIN): one of the target's
        layouts, drawn from `rng`, shifted as a whole, then jittered as usual."""
        spec = self.target(target)
        lo = 2 * self.jitter + HELD_OUT_MARGIN
        hi = lo + HELD_OUT_SPREAD
        demo = {o: self.demo_positions(o) for o in spec.present}
        (x0, x1), (y0, y1) = HELD_OUT_WORKSPACE
        for _ in range(_HELD_OUT_TRIES):
            index = int(rng.integers(len(spec.layouts)))
            shift = rng.uniform(-hi, hi, size=2)
            if np.abs(shift).max() < lo:
                continue
            centres = np.asarray(spec.layouts[index], dtype=np.float64) + shift
            if not ((x0 <= centres[:, 0]).all() and (centres[:, 0] <= x1).all()
                    and (y0 <= centres[:, 1]).all() and (centres[:, 1] <= y1).all()):
                continue
            if all(np.abs(demo[o] - c).max(axis=1).min() >= lo
                   for o, c in zip(spec.present, centres)):
                break
        else:
            raise TaskError(f"{self.name}/{spec.name}: no held-out placement found in "
                            f"{_HELD_OUT_TRIES} draws (layouts too dense for the workspace)")
        positions = {}
        for obj, (x, y) in zip(spec.present, centres):
            dx, dy = rng.uniform(-self.jitter, self.jitter, size=2)
            positions[obj] = (float(x + dx), float(y + dy))
        return Placement(index=index, positions=positions, split="held-out",
                         appearance=self._appearance(spec, rng), yaws=self._yaws(spec, rng))
