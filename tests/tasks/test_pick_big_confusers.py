"""PickBig-confusers: closer sizes, look-alike distractors, spread layouts, and a scene that
looks different every episode; the expert still lifts the big block."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from robograsp.collect import CollectConfig, _run_episode, demo_scene
from robograsp.control.ik import IKController
from robograsp.evaluation.evaluate import schedule
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task

TASK = get_task("pick_big_confusers")


def test_the_blocks_are_close_in_size_and_the_layouts_spread_out() -> None:
    big, small = TASK.object("big_block"), TASK.object("small_block")
    assert 1.0 < big.grasp_width / small.grasp_width < 1.2
    layouts = np.array(TASK.target("big_block").layouts)  # (24, 4 objects, 2)
    assert len({tuple(map(tuple, lay)) for lay in layouts}) == 24
    bigs = layouts[:, 0]
    # The big block is met all over the workspace: both halves in x and in y, often.
    for axis, mid in ((0, 0.5), (1, 0.0)):
        assert 6 <= (bigs[:, axis] < mid).sum() <= 18
    gaps = np.linalg.norm(layouts[:, :, None] - layouts[:, None], axis=-1)
    assert (gaps + np.eye(4) * 9).min() >= 0.11 - 0.0015  # centres rounded to the mm


def test_every_episode_looks_different_and_a_reset_restores_the_built_scene() -> None:
    robot = load_robot_spec("rg6")
    _, p0, _ = demo_scene(TASK, None, 0, 0)
    _, p1, _ = demo_scene(TASK, None, 0, 1)
    assert p0.appearance is not None and p0.appearance != p1.appearance
    assert demo_scene(TASK, None, 0, 0)[1] == p0  # drawn from the stream: repeatable
    with Twin(robot, TASK, "big_block", p0) as twin:
        a = twin.render("front").astype(float)
        twin.reset(p1)
        b = twin.render("front").astype(float)
        twin.reset(p0)
        again = twin.render("front").astype(float)
    assert np.abs(a - b).mean() > 5.0  # lighting and colours, not just positions
    assert np.abs(a - again).max() == 0.0
    # Tasks without appearance randomisation keep their scene as built.
    plain = get_task("pick_big")
    _, q, _ = demo_scene(plain, None, 0, 0)
    assert q.appearance is None


def test_the_expert_lifts_the_big_block_among_confusers(tmp_path: Path) -> None:
    """48 of 48 when the variant was built (24 demo-stream and 24 held-out scenes)."""
    robot = load_robot_spec("rg6")
    ik = IKController(robot)
    cfg = CollectConfig(task=TASK.name, episodes=1, out=tmp_path, record=False)
    scenes = [demo_scene(TASK, None, 4, 0)[:2],
              schedule(TASK.name, None, 1000, 0, "held-out")]
    for name, placement in scenes:
        with Twin(robot, TASK, name, placement, cfg.scene) as twin:
            ok, attempts, grasps, _ = _run_episode(cfg, TASK, twin, ik,
                                                    np.random.default_rng(0), placement.index)
        assert ok and attempts == 1 and grasps == 1, placement
