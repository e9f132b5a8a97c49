"""The one seeded scene draw, and which random stream it comes from: demonstrations and
evaluation never share one.

`draw_scene(task, stream, seed, episode)` is every episode's scene: `robograsp collect`,
the twin in the app and as an arm node (`demo`), `robograsp eval` (`eval` or `held-out`)
and the benchmarks. Targets go round-robin (or the one asked for), then each target's
layouts in turn (or the one asked for); `held-out` shifts a layout into a region no demo
used instead.

A placement (layout index and position jitter) is drawn from a generator seeded with
(stream, seed, episode index). Every demonstration source (`robograsp collect`, the app's
twin, the twin as an arm node) draws from the `demo` stream and `robograsp eval` from the
`eval` stream (seen layouts) or the `held-out` stream (TaskSpec.held_out), so no seed a user picks on either side can make an evaluation rollout meet
a demonstration's exact scene (tests/evaluation/test_placement_streams.py). Before, both
drew from (seed, i) and `reproduce` collected with seeds that its evaluation also used.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from robograsp.errors import ConfigError

if TYPE_CHECKING:
    from robograsp.tasks.spec import Placement, TaskSpec

# Arbitrary distinct tags; changing one re-draws every scene of that stream.
STREAMS = {"demo": 0xDE30, "eval": 0xE7A1, "held-out": 0x4E1D}
# `robograsp eval --seed`'s default. Evaluation scenes come from the `eval` (or `held-out`)
# stream, which no demonstration source draws from, whatever seed either side is given.
DEFAULT_EVAL_SEED = 1000


def placement_rng(stream: str, seed: int, episode: int) -> np.random.Generator:
    """The generator of one episode's scene in `stream` ("demo", "eval" or "held-out")."""
    if stream not in STREAMS:
        raise ConfigError(f"placement stream {stream!r}: expected one of {sorted(STREAMS)}")
    if seed < 0 or episode < 0:
        raise ConfigError(f"seed and episode index must be >= 0, got {seed}, {episode}")
    return np.random.default_rng([STREAMS[stream], seed, episode])


def episode_schedule(task: TaskSpec, target: str | None, i: int,
                     placement: int | None = None) -> tuple[str, int]:
    """Episode i's target and layout index: targets round-robin (or the one `target`),
    then the target's layouts in turn (or the one `placement`)."""
    names = [target] if target else list(task.target_names)
    name = names[i % len(names)]
    if placement is not None:
        return name, placement
    return name, (i // len(names)) % len(task.target(name).layouts)


@dataclass(frozen=True)
class SceneDraw:
    """target: the target's name; placement: where everything stands; rng: the episode's
    generator after the placement (a scripted expert's variation draws on from it)."""

    target: str
    placement: Placement
    rng: np.random.Generator


def draw_scene(task: TaskSpec, stream: str, seed: int, episode: int,
               target: str | None = None, placement: int | None = None) -> SceneDraw:
    """Episode `episode`'s scene in `stream` ("demo", "eval" or "held-out")."""
    name, index = episode_schedule(task, target, episode, placement)
    rng = placement_rng(stream, seed, episode)
    if stream == "held-out":
        return SceneDraw(name, task.held_out(name, rng), rng)
    return SceneDraw(name, task.placement(name, index, rng), rng)
