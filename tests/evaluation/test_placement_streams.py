"""Evaluation never meets a demonstration's scene: demos (collect, the app's twin, the arm
node) draw placements from the `demo` stream and `robograsp eval` from the `eval` stream,
whatever seeds either side uses. Checked on the schedules with the defaults (and with the
seeds `reproduce` uses), and on real collected episodes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robograsp.collect import CollectConfig, _run_episode, collect, demo_scene
from robograsp.control.ik import IKController
from robograsp.data.reader import EpisodeReader
from robograsp.errors import ConfigError
from robograsp.evaluation.evaluate import DEFAULT_SEED, schedule
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import TASKS, get_task
from robograsp.tasks.spec import HELD_OUT_MARGIN, HELD_OUT_WORKSPACE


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


@pytest.mark.parametrize("task_name", sorted(TASKS))
def test_held_out_placements_lie_where_no_demo_ever_was(task_name: str) -> None:
    """Every object of a held-out scene is at least HELD_OUT_MARGIN (per axis) from any
    position a demo could have put the same object at (a layout +- jitter), in any target,
    and inside the workspace the arm and cameras cover."""
    task = get_task(task_name)
    (x0, x1), (y0, y1) = HELD_OUT_WORKSPACE
    for target in task.target_names:
        for i in range(48):
            name, placement = schedule(task_name, target, DEFAULT_SEED, i, "held-out")
            assert placement.split == "held-out"
            for obj, xy in placement.positions.items():
                demo = task.demo_positions(obj)
                gap = float(np.abs(demo - np.asarray(xy)).max(axis=1).min()) - task.jitter
                assert gap >= HELD_OUT_MARGIN - 1e-9, (target, i, obj, xy, gap)
                assert x0 - task.jitter <= xy[0] <= x1 + task.jitter
                assert y0 - task.jitter <= xy[1] <= y1 + task.jitter


def test_held_out_and_seen_splits_differ_and_repeat_per_seed() -> None:
    a = [schedule("pick_cup", None, 1000, i, "held-out")[1].positions for i in range(10)]
    b = [schedule("pick_cup", None, 1000, i, "held-out")[1].positions for i in range(10)]
    c = [schedule("pick_cup", None, 1001, i, "held-out")[1].positions for i in range(10)]
    seen = [schedule("pick_cup", None, 1000, i, "seen")[1].positions for i in range(10)]
    assert a == b, "the same seed must give every model the same held-out placements"
    assert a != c and a != seen
    with pytest.raises(ConfigError, match="placements"):
        schedule("pick_cup", None, 1000, 0, "unseen")


@pytest.mark.parametrize("task_name", sorted(TASKS))
def test_the_expert_picks_on_held_out_placements(task_name: str) -> None:
    """Held-out scenes are reachable and graspable: the scripted expert lifts the target
    (80/80 over all targets when the split was built, 8 per target)."""
    task = get_task(task_name)
    robot = load_robot_spec("rg6")
    ik = IKController(robot)
    cfg = CollectConfig(task=task_name, episodes=1, out=Path("unused"), record=False)
    for i, target in enumerate(task.target_names[:2]):
        _, placement = schedule(task_name, target, DEFAULT_SEED, i, "held-out")
        with Twin(robot, task, target, placement, cfg.scene) as twin:
            ok, attempts, grasps, _ = _run_episode(cfg, task, twin, ik,
                                                    np.random.default_rng(i), placement.index)
        assert ok and attempts == 1 and grasps == 1, (target, placement.positions)
