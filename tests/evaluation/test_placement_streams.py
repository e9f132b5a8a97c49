"""Evaluation never meets a demonstration's scene: demos (collect, the app's twin, the arm
node) draw placements from the `demo` stream and `robograsp eval` from the `eval` stream,
whatever seeds either side uses. Checked on the schedules with the defaults (and with the
seeds `reproduce` uses), and on real collected episodes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robograsp.collect import CollectConfig, collect, demo_scene
from robograsp.data.reader import EpisodeReader
from robograsp.evaluation.evaluate import DEFAULT_SEED, schedule
from robograsp.tasks.registry import TASKS, get_task


def _xy(placement) -> np.ndarray:  # type: ignore[no-untyped-def]
    return np.array([placement.positions[k] for k in sorted(placement.positions)])


@pytest.mark.parametrize("task_name", sorted(TASKS))
def test_no_evaluation_placement_is_a_demo_placement(task_name: str) -> None:
    task = get_task(task_name)
    evals = {}
    for i in range(64):
        name, placement = schedule(task_name, None, DEFAULT_SEED, i)
        evals.setdefault(name, []).append(_xy(placement))
    # Demos with the CLI default (seed 0), with the evaluation's own seed, and with the
    # seeds `reproduce` collects target k with (1000 + k), which it evaluates with 1000.
    seeds = [0, DEFAULT_SEED, *(DEFAULT_SEED + k for k in range(len(task.targets)))]
    closest = np.inf
    for seed in seeds:
        for i in range(64):
            name, placement, _ = demo_scene(task, None, seed, i)
            d = [np.abs(_xy(placement) - e).max() for e in evals.get(name, [])]
            closest = min([closest, *d])
    # Jitter is continuous: two draws agree only if they are the same draw.
    assert closest > 1e-6, f"{task_name}: an evaluation placement repeats a demo's"


def test_collected_episodes_start_where_the_demo_stream_says(tmp_path: Path) -> None:
    """The check above is about the code path `collect` really takes: each episode starts
    on its own demo-stream draw, and nearer to it than to any other scene it could have
    come from. (Episodes are taken in collection order: file names sort by the second
    and a random suffix, so `sorted` mixes up two episodes saved in one second.)"""
    task = get_task("pick_goods")
    result = collect(CollectConfig(task="pick_goods", episodes=2, out=tmp_path, seed=7),
                     progress=False)
    for i, path in enumerate(result.paths):
        with EpisodeReader(path) as r:
            names = list(r.meta.object_names)
            start = r.array("observations/object_poses")[0]

        def off(placement) -> float:  # type: ignore[no-untyped-def]
            return max(float(np.abs(start[names.index(obj)][:2] - np.asarray(xy)).max())
                       for obj, xy in placement.positions.items())

        own = off(demo_scene(task, None, 7, i)[1])
        others = [off(demo_scene(task, None, 7, j)[1]) for j in range(8) if j != i]
        others += [off(schedule("pick_goods", None, s, j)[1])
                   for s in (7, DEFAULT_SEED) for j in range(8)]
        assert own < 1e-3, f"episode {i} starts {own * 1000:.1f} mm from its demo placement"
        assert own < min(others), f"episode {i} is nearer another scene than its own"
